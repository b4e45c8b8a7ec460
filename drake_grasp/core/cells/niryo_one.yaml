# The Niryo One cell (core.station.make_station): the arm with the project's parallel-jaw gripper
# and its wrist RGB-D camera, over the table. A Niryo scenario adds the workspace square, the ArUco
# plates and the objects, and its plant: and camera: sections replace plant_config and the
# camera's intrinsics and depth range here (tests/test_station.py checks that a default Scenario
# gives these values). Schema: drake_grasp.core.cell.Cell.
directives:
- add_model: {name: niryo_one, file: "package://drake_grasp/niryo_one.sdf"}  # welded to the world in its SDF
- add_model: {name: parallel_jaw_gripper, file: "package://drake_grasp/parallel_jaw_gripper.sdf"}
# the gripper's approach axis (base z) along the Niryo tool_link x
- add_weld:
    parent: niryo_one::tool_link
    child: parallel_jaw_gripper::base
    X_PC: {rotation: !Rpy {deg: [0.0, 90.0, 0.0]}}
fixtures:
- add_model: {name: table, file: "package://drake_grasp/table.sdf"}  # welded to the world in its SDF
# 10 ms: every catalogue pick holds (slip < 1 mm but for the drill) at > 4x real time; see
# benchmarks/pick_realtime.py for 2 and 5 ms side by side.
plant_config:
  time_step: 0.01
  discrete_contact_approximation: lagged
  contact_model: hydroelastic_with_fallback
robot:
  arm: niryo_one
  gripper: parallel_jaw_gripper
  arm_actuators: [joint_1, joint_2, joint_3, joint_4, joint_5, joint_6]
  arm_kp: [300.0, 300.0, 200.0, 100.0, 100.0, 50.0]
  arm_kd: [20.0, 20.0, 10.0, 5.0, 3.0, 2.0]
  gripper_kp: 2000.0
  gripper_kd: 20.0
# RealSense D435-like colour stream with aligned depth, on the palm beside the fingers, looking
# along the approach (core.assets.WRIST_CAMERA_XYZ, _RPY: camera x = gripper y, y = -gripper x).
camera:
  name: wrist_camera
  width: 640
  height: 480
  focal: !FocalLength {x: 615.0, y: 615.0}  # ~55 deg horizontal field of view
  center_x: 319.5
  center_y: 239.5
  clipping_near: 0.01
  clipping_far: 10.0
  z_near: 0.10
  z_far: 3.0
  X_PB:
    base_frame: parallel_jaw_gripper::base
    translation: [-0.050, 0.0, 0.020]
    rotation: !Rpy {deg: [0.0, 0.0, 90.0]}
  renderer_name: vtk
  renderer_class: !RenderEngineVtkParams {backend: EGL}  # headless
  rgb: true
  depth: true
  label: true
