"""calib.toml: loading, checks with clear errors, the projection contract and the mirror flips."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest

from vision.calib import Calibration, default_calib_path, load_calib, sim_calib
from vision.errors import VisionError


def _data() -> dict:
    return tomllib.loads(default_calib_path().read_text())


def test_sim_calibration_has_five_views_in_the_frame():
    c = sim_calib()
    assert (c.width, c.height) == (1280, 960)
    assert set(c.views) == {"top", "front", "back", "left", "right"}
    assert c.fingertip_rgb == (255, 140, 0)
    assert c.frame_code is not None


def test_projection_follows_the_design_formula():
    view = sim_calib().views["top"]
    p = np.array([10.0, -20.0, 55.0])
    u, v = view.project(p)
    # top: u_axis +y, v_axis +x
    assert u == pytest.approx(view.origin_px[0] + p[1] / view.mm_per_px)
    assert v == pytest.approx(view.origin_px[1] + p[0] / view.mm_per_px)
    assert view.to_hand(np.array([u, v])) == pytest.approx([p[1], p[0]])


@pytest.mark.parametrize("flip", ["none", "horizontal", "vertical", "both"])
def test_mirror_round_trip(flip):
    data = _data()
    data["views"]["front"]["flip"] = flip
    view = Calibration.from_dict(data).views["front"]
    uv = np.array([[3.25, 7.5], [100.0, 250.75]])
    assert view.from_composite(view.to_composite(uv)) == pytest.approx(uv)
    img = np.zeros((960, 1280), np.uint8)
    pixel = np.array([3.0, 7.0])
    xy = np.round(view.to_composite(pixel)).astype(int)
    img[xy[1], xy[0]] = 255
    crop = view.crop(img)
    assert crop[7, 3] == 255


def test_view_direction_is_u_cross_v():
    c = sim_calib()
    assert c.views["top"].look == pytest.approx([0, 0, -1])
    assert c.views["left"].look == pytest.approx([-1, 0, 0])
    assert c.views["right"].look == pytest.approx([1, 0, 0])


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda d: d["views"]["top"].update(region=[1000, 0, 424, 420]), "does not fit"),
        (lambda d: d["views"]["top"].update(flip="sideways"), "flip"),
        (lambda d: d["views"]["top"].update(u_axis="+w"), "u_axis"),
        (lambda d: d["views"]["top"].update(v_axis="+y"), "different hand axes"),
        (lambda d: d["views"]["top"].update(mm_per_px=0), "positive"),
        (lambda d: d["views"].update(side={}), "unknown view"),
        (lambda d: d.pop("image"), "[image]"),
    ],
)
def test_bad_calibrations_are_named(edit, message):
    data = _data()
    edit(data)
    with pytest.raises(VisionError, match=message.replace("[", r"\[").replace("]", r"\]")):
        Calibration.from_dict(data, "my.toml")


def test_load_errors_name_the_file(tmp_path):
    with pytest.raises(VisionError, match="not found"):
        load_calib(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[image\n")
    with pytest.raises(VisionError, match=r"bad\.toml: not valid TOML"):
        load_calib(bad)


def test_frame_of_the_wrong_size_is_refused():
    c = sim_calib()
    c.check_frame(np.zeros((960, 1280, 3), np.uint8))
    with pytest.raises(VisionError, match=r"640×480 but .* is for 1280×960"):
        c.check_frame(np.zeros((480, 640, 3), np.uint8))
    with pytest.raises(VisionError, match="uint8"):
        c.check_frame(np.zeros((960, 1280, 3), np.float32))


@pytest.mark.parametrize(
    ("find", "replace", "words"),
    [
        # issue 15, item 3: each of these reconstructed "100 %" or "0 reconstructed" with exit 0
        ("origin_px = [211.5, 190.0]", "origin_px = [nan, 190.0]", ["views.top.origin_px", "finite number"]),
        ("origin_px = [211.5, 190.0]", "origin_px = [inf, 190.0]", ["views.top.origin_px", "finite number"]),
        ("origin_px = [211.5, 190.0]", "origin_px = [1e300, 190.0]", ["views.top.origin_px", "≤ 65535"]),
        (
            "fingertip_rgb = [255, 140, 0]",
            "fingertip_rgb = [300, 140, -5]",
            ["markers.fingertip_rgb", "≤ 255"],
        ),
        ("marker_radius_mm = 8.0", "marker_radius_mm = -8.0", ["markers.marker_radius_mm", "positive"]),
        ("marker_radius_mm = 8.0", "marker_radius_mm = 0.0", ["markers.marker_radius_mm", "positive"]),
        ('flip = "horizontal"', 'flipp = "both"', ["flipp", "did you mean flip?"]),
        ("[image]", "[imagee]", ["imagee", "did you mean image?"]),
    ],
)
def test_the_bad_calibrations_of_the_reliability_issue_are_refused_in_one_line(
    tmp_path, find, replace, words
):
    text = default_calib_path().read_text(encoding="utf-8")
    assert find in text
    path = tmp_path / "calib.toml"
    path.write_text(text.replace(find, replace, 1), encoding="utf-8")
    with pytest.raises(VisionError) as info:
        load_calib(path)
    message = str(info.value)
    assert message.startswith(f"{path}:") and "\n" not in message, message
    for w in words:
        assert w in message, message


def test_a_rig_file_given_as_the_calibration_says_what_a_calibration_looks_like() -> None:
    rig = default_calib_path().parents[1] / "rigs" / "sim.toml"
    with pytest.raises(VisionError, match=r"this is a rig file .* \[image\] .* \[views\.NAME\]"):
        load_calib(rig)
