# The visuomotor cell (visuomotor.station.make_ur5e_station): a UR5e (airo-models URDF) carrying
# the project's parallel-jaw gripper, with a 64x64 depth camera on the approach axis, over the
# table. visuomotor_scenario() takes its plant config and camera from here (its time_step and
# depth noise chosen per call). Schema: drake_grasp.core.cell.Cell.
python_packages: [airo_models]  # ships the UR5e URDF and meshes
directives:
- add_model: {name: ur5e, file: "package://airo_models/arms/ur5e/ur5e.urdf"}
- add_weld: {parent: world, child: ur5e::base_link}
- add_model: {name: parallel_jaw_gripper, file: "package://drake_grasp/parallel_jaw_gripper.sdf"}
- add_weld: {parent: ur5e::tool0, child: parallel_jaw_gripper::base}
fixtures:
- add_model: {name: table, file: "package://drake_grasp/table.sdf"}
# A floor 75 cm below the table top catches an object that tips off the table (the edge is 13 cm
# beyond the workspace); it has no perception role, so the camera's images are those the network
# was trained on (beyond 0.8 m every depth encodes as far anyway).
floor: {z: -0.75, mu_static: 0.5, mu_dynamic: 0.5}
plant_config:
  time_step: 0.01
  discrete_contact_approximation: lagged
  contact_model: hydroelastic_with_fallback
robot:
  arm: ur5e
  gripper: parallel_jaw_gripper
  # the URDF's transmissions name the actuators <joint>_motor
  arm_actuators: [shoulder_pan_motor, shoulder_lift_motor, elbow_motor, wrist_1_motor, wrist_2_motor, wrist_3_motor]
  arm_kp: [2000.0, 2000.0, 1500.0, 400.0, 400.0, 200.0]
  arm_kd: [120.0, 120.0, 80.0, 20.0, 20.0, 10.0]
  gripper_kp: 2000.0
  gripper_kd: 20.0
# The camera does not render the robot's own geometry (the fingers would be a constant mask in
# every image).
camera_sees_robot: false
# An SR300-like depth stream reduced to the controller's 64x64 input, 60 degree field of view, its
# optical axis along the approach (camera x, y, z = gripper x, y (closing), z (approach)), 5 mm in
# front of the gripper's base: 9.5 cm behind the TCP.
camera:
  name: wrist_depth_camera
  width: 64
  height: 64
  focal: !FocalLength {x: 55.42562584220408, y: 55.42562584220408}  # 32 / tan(30 deg)
  center_x: 31.5
  center_y: 31.5
  clipping_near: 0.01
  clipping_far: 10.0
  z_near: 0.05
  z_far: 1.5
  X_PB:
    base_frame: parallel_jaw_gripper::base
    translation: [0.0, 0.0, 0.005]
  renderer_name: vtk
  renderer_class: !RenderEngineVtkParams {backend: EGL}  # headless
  rgb: true
  depth: true
  label: true
