"""An object's sheet (`drake-grasp object show`): each rest pose drawn on the table with the
ground-truth antipodal grasps executable straight down in it (contact pairs, green), its mass, size
and whether it fits the gripper."""

from __future__ import annotations

import numpy as np

from drake_grasp.core import antipodal, assets
from drake_grasp.core.objects import ObjectModel, _rpy_matrix


def _down(c):
    return np.tile([0.0, 0.0, -1.0], (len(c), 1))


def rest_grasps(model: ObjectModel, n_samples: int = 600):
    """[(rest pose, X_WO 4x4 on the table at the origin, world grasps executable from above)]."""
    gt = antipodal.sample_antipodal(model, n_samples=n_samples, rng=np.random.default_rng(0))
    out = []
    for rest in model.rest_poses:
        R = _rpy_matrix(rest.rpy)
        X = np.eye(4)
        X[:3, :3] = R
        X[:3, 3] = [0.0, 0.0, model.rest_height(rest.rpy)]
        gw = gt.transformed(X)
        idx = antipodal.grasps_in_world(gw, _down, [(model, X)]) if len(gt) else np.zeros(0, int)
        out.append((rest, X, gw, idx))
    return out


def render_object_sheet(model: ObjectModel, out_png, max_grasps: int = 25) -> dict:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    V, F, _ = antipodal.object_mesh(model)
    poses = rest_grasps(model)
    n = max(len(poses), 1)
    fig = plt.figure(figsize=(4.2 * n, 4.6))
    size = np.ptp(V, axis=0)
    fits = any(len(idx) for *_, idx in poses)
    for k, (rest, X, gw, idx) in enumerate(poses):
        ax = fig.add_subplot(1, n, k + 1, projection="3d")
        W = V @ X[:3, :3].T + X[:3, 3]
        ax.add_collection3d(Poly3DCollection(W[F], facecolor=model.rgba[:3], edgecolor="none", alpha=0.55))
        for j in idx[:max_grasps]:
            c, a, w = gw.center[j], gw.axis[j], gw.width[j]
            p1, p2 = c - a * w / 2, c + a * w / 2
            ax.plot(*np.stack([p1, p2]).T, color="green", lw=1.5)
            ax.scatter(*np.stack([p1, p2]).T, color="darkgreen", s=6)
        r = float(np.max(np.ptp(W, axis=0))) / 2 + 0.01
        mid = W.mean(axis=0)
        ax.set_xlim(mid[0] - r, mid[0] + r)
        ax.set_ylim(mid[1] - r, mid[1] + r)
        ax.set_zlim(0, 2 * r)
        ax.set_box_aspect((1, 1, 1))
        ax.view_init(elev=35, azim=-60)
        ax.set_title(f"{rest.name}: {len(idx)} top-down grasps", fontsize=9)
        ax.tick_params(labelsize=6)
    fig.suptitle(f"{model.name}: {model.mass() * 1000:.0f} g, {size[0] * 100:.1f} x {size[1] * 100:.1f} x "
                 f"{size[2] * 100:.1f} cm; fits the {2 * assets.GRIPPER_MAX_Q * 100:.0f} cm gripper: "
                 f"{'yes' if fits else 'no'}", fontsize=10)
    fig.tight_layout()
    fig.savefig(out_png, dpi=110)
    plt.close(fig)
    return {"name": model.name, "mass_kg": model.mass(), "size_cm": [round(float(v) * 100, 1) for v in size],
            "fits_gripper": bool(fits), "rest_poses": [{"name": r.name, "top_down_grasps": int(len(i))}
                                                        for r, _, _, i in poses]}
