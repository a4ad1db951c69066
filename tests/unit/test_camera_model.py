"""The pinhole view model: a mirror view is the flipped image of a virtual camera, rays invert projection,
and calib.toml states the model per view."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from sim.optics import pinhole_toml
from vision.calib import Calibration, load_calib, sim_calib
from vision.camera_model import PinholeCamera, PinholeView
from vision.errors import VisionError

ROOT = Path(__file__).resolve().parents[2]
CAMERA = PinholeCamera(1350.0, 1360.0, 650.2, 470.7, (-0.11, 0.05, 0.0021, -0.0017, -0.01))


def _mirror_case(flip: str) -> tuple[np.ndarray, np.ndarray, PinholeView, tuple[int, int, int, int]]:
    """A real camera 700 mm from the hand seeing it through a mirror (one reflection for a horizontal or
    vertical flip, two for ``both``); returns the composite pixels of hand points, the points, and the view
    whose virtual camera the calib would state."""
    rng = np.random.default_rng(3)
    points = rng.uniform([-40, -40, 0], [40, 40, 120], (50, 3))
    r0, _ = cv2.Rodrigues(np.array([0.1, -0.2, 0.05]))
    t0 = np.array([-20.0, 30.0, 700.0])
    n = np.array([0.3, -0.2, 0.93])
    n /= np.linalg.norm(n)
    d = -150.0
    m = np.eye(3) - 2 * np.outer(n, n)
    reflect = m if flip != "both" else np.eye(3)  # two reflections in the same plane: none; keep it simple
    shift = 2 * d * n if flip != "both" else np.zeros(3)
    mirrored = points @ reflect.T + shift
    f = np.diag(
        [-1.0 if flip in ("horizontal", "both") else 1.0, -1.0 if flip in ("vertical", "both") else 1.0, 1.0]
    )
    if flip == "both":  # a 180° image rotation: a proper camera rotated about its axis
        f = np.diag([-1.0, -1.0, 1.0])
    xy, _ = cv2.projectPoints(
        mirrored.reshape(-1, 1, 3), cv2.Rodrigues(r0)[0], t0, CAMERA.matrix, np.array(CAMERA.dist)
    )
    rv = f @ r0 @ reflect
    tv = f @ (r0 @ shift + t0)
    region = (100, 60, 900, 800)
    view = PinholeView("v", region, flip, CAMERA, tuple(cv2.Rodrigues(rv)[0].ravel()), tuple(tv))
    return xy.reshape(-1, 2), points, view, region


@pytest.mark.parametrize("flip", ["horizontal", "vertical", "both"])
def test_a_mirror_view_is_the_flipped_image_of_its_virtual_camera(flip: str) -> None:
    composite, points, view, _ = _mirror_case(flip)
    if flip in ("horizontal", "vertical"):
        assert np.linalg.det(view.rotation) == pytest.approx(1.0)
    np.testing.assert_allclose(view.to_composite(view.project(points)), composite, atol=1e-6)


def test_rays_invert_the_projection_through_the_distortion() -> None:
    _, points, view, _ = _mirror_case("horizontal")
    origins, dirs = view.rays(view.project(points))
    w = points - origins
    off_ray = w - (w * dirs).sum(axis=1, keepdims=True) * dirs
    assert np.abs(off_ray).max() < 1e-5
    assert np.all((w * dirs).sum(axis=1) > 0)  # away from the camera, toward the scene


def test_points_behind_the_camera_do_not_project() -> None:
    _, _, view, _ = _mirror_case("horizontal")
    behind = view.center - 100.0 * view.look
    assert np.isnan(view.project(behind[None])).all()


def test_orthographic_rays_are_parallel_and_through_their_pixel() -> None:
    view = sim_calib().views["front"]
    p = np.array([[10.0, -3.0, 80.0], [-20.0, 5.0, 30.0]])
    origins, dirs = view.rays(view.project(p))
    np.testing.assert_allclose(dirs, np.repeat(view.look[None], 2, axis=0))
    np.testing.assert_allclose(view.project(origins), view.project(p), atol=1e-9)


def test_the_shipped_pinhole_calibration_is_the_generator_output() -> None:
    shipped = (ROOT / "examples" / "calib" / "sim_pinhole.toml").read_text(encoding="utf-8")
    assert shipped == pinhole_toml(sim_calib()), "regenerate it with sim.optics.pinhole_toml"


def test_the_pinhole_rig_agrees_with_the_orthographic_one_at_the_hand_centre() -> None:
    ortho, pin = sim_calib(), load_calib(ROOT / "examples" / "calib" / "sim_pinhole.toml")
    centre = np.array([0.0, 0.0, 55.0])
    for name, view in ortho.views.items():
        np.testing.assert_allclose(pin.views[name].project(centre), view.project(centre), atol=0.01)
        assert float(pin.views[name].mm_per_px_at(centre)) == pytest.approx(view.mm_per_px, rel=0.02)


def _calib(view: dict, camera: dict | None = None) -> dict:
    data = {"image": {"width": 640, "height": 480}, "views": {"top": view}}
    if camera is not None:
        data["camera"] = camera
    return data


PIN = {"model": "pinhole", "region": [0, 0, 300, 300], "flip": "none", "rvec": [0, 0, 0], "tvec": [0, 0, 600]}
CAM = {"fx": 900.0, "fy": 900.0, "cx": 320.0, "cy": 240.0, "dist": [0.0, 0.0, 0.0, 0.0, 0.0]}


def test_a_pinhole_view_parses_with_its_camera() -> None:
    c = Calibration.from_dict(_calib(PIN, CAM))
    assert c.models == {"pinhole"} and isinstance(c.views["top"], PinholeView)
    np.testing.assert_allclose(c.views["top"].project(np.zeros(3)), [320.0, 240.0])


@pytest.mark.parametrize(
    ("view", "camera", "says"),
    [
        (PIN, None, "needs the [camera] table"),
        ({**PIN, "mm_per_px": 0.5}, CAM, "mm_per_px is a key of the other camera model"),
        ({k: v for k, v in PIN.items() if k != "tvec"}, CAM, "tvec: missing"),
        ({**PIN, "model": "orthographic"}, CAM, "rvec is a key of the other camera model"),
        ({**PIN, "tvec": [0, 0]}, CAM, "tvec"),
        (PIN, {**CAM, "fx": -1.0}, "fx"),
        (PIN, {**CAM, "dist": [0.0, 0.0]}, "dist"),
        (PIN, {**CAM, "fy": float("nan")}, "fy"),
    ],
)
def test_bad_pinhole_tables_are_refused_naming_the_key(view: dict, camera: dict | None, says: str) -> None:
    with pytest.raises(VisionError, match=r"views\.top|camera") as err:
        Calibration.from_dict(_calib(view, camera), "c.toml")
    assert says.split(":")[0] in str(err.value)
