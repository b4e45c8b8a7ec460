"""niryo.view: GR-ConvNet's crop stays the source's unless the object cannot fit in it."""

import math

import numpy as np
import pytest

from drake_grasp.niryo.view import DEFAULT_VIEW, FIT_VIEW, SOURCE_VIEW, ViewConfig, fit_view, object_box

W, H, F = 640, 480, 600.0


def table_depth(tilt_deg: float = 0.0, distance: float = 0.4) -> np.ndarray:
    """Depth of a table plane seen by a pinhole camera, tilted about the image's x axis."""
    v, u = np.mgrid[0:H, 0:W].astype(float)
    rays = np.stack([(u - W / 2) / F, (v - H / 2) / F, np.ones_like(u)], axis=-1)
    t = math.radians(tilt_deg)
    n = np.array([0.0, math.sin(t), math.cos(t)])
    return (distance / (rays @ n)).astype(np.float32)


def with_block(depth, u0, v0, u1, v1, height=0.04):
    d = depth.copy()
    d[v0:v1, u0:u1] -= height
    return d


CENTRE = (320.0, 240.0)


@pytest.mark.parametrize("tilt", [0.0, 25.0])
def test_an_object_that_fits_keeps_the_source_crop(tilt):
    d = with_block(table_depth(tilt), 260, 200, 380, 290)
    c, zoom = fit_view(d, CENTRE, view=FIT_VIEW)
    assert zoom == 1.0 and tuple(c) == CENTRE
    assert object_box(d, CENTRE, 224) == (260, 200, 380, 290)


@pytest.mark.parametrize("tilt", [0.0, 25.0])
def test_a_long_object_is_centred_and_zoomed_out_to_fit(tilt):
    d = with_block(table_depth(tilt), 200, 210, 500, 270)  # 300 px long, off the workspace centre
    c, zoom = fit_view(d, CENTRE, view=FIT_VIEW)
    assert c == pytest.approx([350.0, 240.0])
    assert zoom == pytest.approx((300 + 2 * FIT_VIEW.margin_px) / 224)
    # the crop it gives holds the object with the margin to spare
    half = 224 * zoom / 2
    assert c[0] - half <= 200 - FIT_VIEW.margin_px + 1e-9 and c[0] + half >= 500 + FIT_VIEW.margin_px - 1e-9


def test_zoom_is_capped():
    d = with_block(table_depth(), 10, 200, 630, 260)
    assert fit_view(d, CENTRE, view=FIT_VIEW)[1] == FIT_VIEW.max_zoom


def test_thin_plates_and_objects_outside_the_crop_do_not_count():
    d = with_block(table_depth(), 300, 220, 340, 260)
    d = with_block(d, 100, 150, 600, 200, height=0.003)  # a 3 mm plate across the image
    d = with_block(d, 500, 400, 600, 470)  # another object, clear of the crop
    assert object_box(d, CENTRE, 224) == (300, 220, 340, 260)
    assert fit_view(d, CENTRE, view=FIT_VIEW)[1] == 1.0


def test_no_object_or_no_depth_keeps_the_source_crop():
    assert fit_view(table_depth(), CENTRE, view=FIT_VIEW) == (pytest.approx(CENTRE), 1.0)
    assert fit_view(np.zeros((H, W), np.float32), CENTRE, view=FIT_VIEW) == (pytest.approx(CENTRE), 1.0)


def test_the_source_view_is_the_default_and_never_moves():
    assert DEFAULT_VIEW == SOURCE_VIEW and not DEFAULT_VIEW.fit_object
    d = with_block(table_depth(), 200, 210, 500, 270)
    for view in (SOURCE_VIEW, DEFAULT_VIEW):
        c, zoom = fit_view(d, CENTRE, view=view)
        assert zoom == 1.0 and tuple(c) == CENTRE


@pytest.mark.parametrize("field,value", [("margin_px", -1), ("min_height_m", 0.0), ("max_zoom", 0.9)])
def test_bad_view_settings_are_named(field, value):
    with pytest.raises(ValueError, match=field):
        ViewConfig(**{field: value})


def test_the_campaign_config_records_a_fitted_view_and_keeps_the_default_one_unchanged():
    import dataclasses

    from drake_grasp.niryo.trial import DEFAULT_TRIAL

    assert "view" not in DEFAULT_TRIAL.as_config()  # campaigns stored before the field still resume
    fitted = dataclasses.replace(DEFAULT_TRIAL, view=FIT_VIEW).as_config()
    assert fitted["view"]["fit_object"] is True and fitted["variation"] == DEFAULT_TRIAL.as_config()["variation"]


def test_the_cli_view_flag_sets_the_trial_config():
    from drake_grasp.cli.app import build_parser
    from drake_grasp.cli.niryo import _trial_config

    p = build_parser()
    assert _trial_config(p.parse_args(["experiment", "niryo"])).view == SOURCE_VIEW
    assert _trial_config(p.parse_args(["experiment", "niryo", "--view", "fit"])).view == FIT_VIEW
