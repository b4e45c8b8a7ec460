"""Four household-like test objects made in code (none is in the catalogue or among the procedural
training shapes): a mug with a handle, a bottle, a book-like slab and a torus. `write_test_objects`
writes them as mesh files in metres, for `drake-grasp object add` and the tests."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np


def _revolve(profile: np.ndarray, sections: int = 48):
    """A closed solid of revolution about z from a (K, 2) profile of (radius, z), listed from the
    axis at the bottom, round the outside, back to the axis at the top."""
    import trimesh

    return trimesh.creation.revolve(np.asarray(profile, float), sections=sections)


def mug():
    """8 cm tall, 7 cm across, 4 mm walls, a 12 mm-thick C handle: 10 cm wide with the handle."""
    import trimesh

    r_out, h, wall, base = 0.035, 0.08, 0.004, 0.006
    profile = [(0.0, 0.0), (r_out, 0.0), (r_out, h), (r_out - wall, h), (r_out - wall, base), (0.0, base)]
    cup = _revolve(profile)
    if cup.volume < 0:
        cup.invert()
    # the handle: a half ring of a torus (major radius 2.2 cm, tube 6 mm) in the x-z plane, outside
    ring = trimesh.creation.torus(major_radius=0.022, minor_radius=0.006, major_sections=48, minor_sections=16)
    ring.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 2, [1, 0, 0]))
    ring.apply_translation([r_out - 0.004, 0.0, h / 2])
    keep = trimesh.creation.box(extents=[0.06, 0.03, 0.08])
    keep.apply_translation([r_out - 0.004 + 0.03, 0.0, h / 2])
    handle = trimesh.boolean.intersection([ring, keep], engine="manifold")
    solid = trimesh.boolean.union([cup, handle], engine="manifold")
    inside = trimesh.creation.cylinder(radius=r_out - wall, height=h, sections=48)
    inside.apply_translation([0, 0, base + h / 2])
    return trimesh.boolean.difference([solid, inside], engine="manifold")


def bottle():
    """A 16 cm bottle: a 6.4 cm body, a shoulder, a 2.6 cm neck and a lip."""
    profile = [(0.0, 0.0), (0.030, 0.0), (0.032, 0.004), (0.032, 0.10), (0.024, 0.118), (0.014, 0.13),
               (0.013, 0.15), (0.015, 0.152), (0.015, 0.16), (0.0, 0.16)]
    return _revolve(profile)


def book():
    """A 15 x 21 cm, 3 cm-thick book with rounded spine edges (lying flat, grasped across its thickness)."""
    import trimesh

    slab = trimesh.creation.box(extents=[0.03, 0.15, 0.21])
    spine = trimesh.creation.cylinder(radius=0.015, height=0.21, sections=32)
    spine.apply_translation([0.0, -0.075, 0.0])
    return trimesh.boolean.union([slab, spine], engine="manifold")


def notebook():
    """A pocket notebook: 7 x 11 cm, 2.5 cm thick, rounded spine; lying flat it is grasped across its
    7 cm width (the 15 x 21 cm `book` lying flat is wider than the opening: only its edges are)."""
    import trimesh

    slab = trimesh.creation.box(extents=[0.07, 0.11, 0.025])
    spine = trimesh.creation.cylinder(radius=0.0125, height=0.11, sections=32)
    spine.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 2, [1, 0, 0]))
    spine.apply_translation([-0.035, 0.0, 0.0])
    return trimesh.boolean.union([slab, spine], engine="manifold")


def torus():
    """A 9 cm ring of 1.6 cm tube (outer diameter 9 cm, hole 5.8 cm)."""
    import trimesh

    return trimesh.creation.torus(major_radius=0.037, minor_radius=0.008, major_sections=48, minor_sections=20)


TEST_OBJECTS = {"mug": mug, "bottle": bottle, "book": book, "notebook": notebook, "torus": torus}

# Bottle-like training shapes of other proportions than `bottle` (docs/objects.md: the fine-tuning
# tried for the lying bottle), (radius, z) profiles in metres.
TRAINING_PROFILES = {
    "train_bottle_a": [(0.0, 0.0), (0.026, 0.0), (0.028, 0.004), (0.028, 0.085), (0.018, 0.105), (0.011, 0.115),
                       (0.011, 0.14), (0.0, 0.14)],
    "train_bottle_b": [(0.0, 0.0), (0.033, 0.0), (0.035, 0.005), (0.035, 0.12), (0.026, 0.14), (0.015, 0.155),
                       (0.014, 0.18), (0.0, 0.18)],
    "train_jar": [(0.0, 0.0), (0.036, 0.0), (0.038, 0.005), (0.038, 0.095), (0.032, 0.105), (0.032, 0.12), (0.0, 0.12)],
    "train_flask": [(0.0, 0.0), (0.022, 0.0), (0.030, 0.03), (0.030, 0.07), (0.012, 0.10), (0.011, 0.125), (0.0, 0.125)],
}


def _training_shape(name):
    def make():
        m = _revolve(np.array(TRAINING_PROFILES[name]))
        if m.volume < 0:
            m.invert()
        return m
    return make


TRAINING_OBJECTS = {name: _training_shape(name) for name in TRAINING_PROFILES}


def write_test_objects(folder, kinds=tuple(TEST_OBJECTS), suffix: str = ".obj") -> dict[str, Path]:
    """Writes each object (of TEST_OBJECTS or TRAINING_OBJECTS) as folder/NAME.obj (or .stl, .ply);
    name -> path."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    out = {}
    for k in kinds:
        p = folder / f"{k}{suffix}"
        {**TEST_OBJECTS, **TRAINING_OBJECTS}[k]().export(str(p))
        out[k] = p
    return out
