"""Human keypoints: bending from constructed geometry, file formats, clear rejections, the generator."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from analysis.errors import AnalysisError
from analysis.human import (
    HUMAN_FINGERS,
    KEYPOINT_NAMES,
    chain_bending_deg,
    chain_indices,
    generate_human_grasp,
    load_human,
    save_human,
)


def planar_hand(joint_deg: dict[str, tuple[float, float, float]], frames: int = 3) -> np.ndarray:
    """Keypoints (frames, 21, 3) of a flat hand: each finger a chain of 30 mm segments in its own x–z plane,
    the segment after joint j turned by the given angles (base joint, first, second interior joint), built
    here with cos/sin rather than by the code under test."""
    kp = np.zeros((frames, 21, 3))
    bases_y = {"thumb": 25.0, "index": 20.0, "middle": 5.0, "ring": -10.0, "little": -25.0}
    bases_z = {"thumb": 30.0, "index": 90.0, "middle": 92.0, "ring": 88.0, "little": 80.0}
    for f in HUMAN_FINGERS:
        a0, a1, a2 = (math.radians(a) for a in joint_deg.get(f, (0.0, 0.0, 0.0)))
        p = np.array([0.0, bases_y[f], bases_z[f]])
        pts = [p]
        heading = a0  # angle of the segment from +z toward +x
        for turn in (0.0, a1, a2):
            heading += turn
            p = p + 30.0 * np.array([math.sin(heading), 0.0, math.cos(heading)])
            pts.append(p)
        kp[:, chain_indices(f), :] = np.array(pts[:4])
    return kp


def test_straight_fingers_have_zero_bending():
    kp = planar_hand({})
    for f in HUMAN_FINGERS:
        assert chain_bending_deg(kp, f) == pytest.approx(np.zeros(3), abs=1e-9)


def test_bending_is_the_sum_of_the_interior_turns():
    # Index: interior joints turned 30° and 45°: included angles 150° and 135° → (180 − 150) + (180 − 135) = 75°.
    kp = planar_hand({"index": (0.0, 30.0, 45.0), "ring": (0.0, 90.0, 0.0)})
    assert chain_bending_deg(kp, "index") == pytest.approx(np.full(3, 75.0))
    assert chain_bending_deg(kp, "ring") == pytest.approx(np.full(3, 90.0))
    assert chain_bending_deg(kp, "middle") == pytest.approx(np.zeros(3), abs=1e-9)


def test_base_joint_uses_the_wrist():
    # The index chain starts at (0, 20, 90); its first segment heads 20° toward +x from +z. The wrist → base
    # direction is (0, 20, 90)/|…|; the angle between it and the first segment, computed here by hand:
    kp = planar_hand({"index": (20.0, 30.0, 0.0)})
    base_dir = np.array([0.0, 20.0, 90.0]) / math.hypot(20.0, 90.0)
    seg = np.array([math.sin(math.radians(20)), 0.0, math.cos(math.radians(20))])
    base_angle = math.degrees(math.acos(float(base_dir @ seg)))
    assert chain_bending_deg(kp, "index", include_base_joint=False) == pytest.approx(np.full(3, 30.0))
    assert chain_bending_deg(kp, "index", include_base_joint=True) == pytest.approx(
        np.full(3, 30.0 + base_angle)
    )


def test_coincident_points_give_nan_not_a_number():
    kp = planar_hand({})
    kp[0, chain_indices("index")[2]] = kp[0, chain_indices("index")[1]]
    out = chain_bending_deg(kp, "index")
    assert math.isnan(out[0]) and out[1] == pytest.approx(0.0, abs=1e-9)


def test_keypoint_names_follow_mediapipe_order():
    assert len(KEYPOINT_NAMES) == 21
    assert KEYPOINT_NAMES[:5] == ("wrist", "thumb_cmc", "thumb_mcp", "thumb_ip", "thumb_tip")
    assert KEYPOINT_NAMES[5] == "index_mcp" and KEYPOINT_NAMES[20] == "little_tip"


@pytest.mark.parametrize("suffix", [".csv", ".json", ".npy"])
def test_round_trip(tmp_path, suffix):
    seq = generate_human_grasp(fps=10.0, seed=2)
    path = save_human(seq, tmp_path / f"h{suffix}")
    back = load_human(path, fps=10.0)
    np.testing.assert_allclose(back.keypoints, seq.keypoints, atol=1e-3)
    np.testing.assert_allclose(back.time_s, seq.time_s, atol=1e-6)
    if suffix != ".npy":
        assert list(back.stage) == list(seq.stage)
        assert [s.name for s in back.stages()] == ["rest", "grasp", "hold", "bidirectional", "release"]


def test_metres_are_scaled_to_mm(tmp_path):
    seq = generate_human_grasp(fps=10.0, seed=2)
    path = tmp_path / "m.json"
    path.write_text(json.dumps({"units": "m", "keypoints": (seq.keypoints / 1000.0).tolist()}))
    back = load_human(path, fps=10.0)
    np.testing.assert_allclose(back.keypoints, seq.keypoints, atol=1e-9)


def test_npy_flat_63_columns_accepted(tmp_path):
    seq = generate_human_grasp(fps=10.0, seed=2)
    np.save(tmp_path / "flat.npy", seq.keypoints.reshape(-1, 63))
    assert load_human(tmp_path / "flat.npy").keypoints.shape == seq.keypoints.shape


@pytest.mark.parametrize(
    ("shape", "match"),
    [((10, 21, 2), "2-D keypoints"), ((10, 20, 3), r"\(frames, 21, 3\)"), ((10, 64), r"got \(10, 64\)")],
)
def test_wrong_shape_rejected(tmp_path, shape, match):
    np.save(tmp_path / "bad.npy", np.ones(shape))
    with pytest.raises(AnalysisError, match=match):
        load_human(tmp_path / "bad.npy")


def test_little_finger_first_rejected(tmp_path):
    kp = generate_human_grasp(fps=10.0, seed=2).keypoints
    order = [0] + [i for f in reversed(HUMAN_FINGERS) for i in chain_indices(f)]
    np.save(tmp_path / "rev.npy", kp[:, order, :])
    with pytest.raises(AnalysisError, match="thumb's base"):
        load_human(tmp_path / "rev.npy")


def test_wrist_last_rejected(tmp_path):
    kp = generate_human_grasp(fps=10.0, seed=2).keypoints
    np.save(tmp_path / "wl.npy", np.concatenate([kp[:, 1:, :], kp[:, :1, :]], axis=1))
    with pytest.raises(AnalysisError, match="MediaPipe/FreiHAND order"):
        load_human(tmp_path / "wl.npy")


def test_tip_to_base_chains_rejected(tmp_path):
    kp = generate_human_grasp(fps=10.0, seed=2).keypoints
    order = [0] + [i for f in HUMAN_FINGERS for i in reversed(chain_indices(f))]
    np.save(tmp_path / "tb.npy", kp[:, order, :])
    with pytest.raises(AnalysisError, match="not farther from the wrist"):
        load_human(tmp_path / "tb.npy")


def test_csv_missing_column_named(tmp_path):
    seq = generate_human_grasp(fps=10.0, seed=2)
    path = save_human(seq, tmp_path / "h.csv")
    lines = path.read_text().splitlines()
    lines[0] = lines[0].replace("ring_dip_y_mm", "ring_dip_why_mm")
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(AnalysisError, match="ring_dip_y_mm"):
        load_human(path)


def test_csv_bad_cell_names_line_and_column(tmp_path):
    seq = generate_human_grasp(fps=10.0, seed=2)
    path = save_human(seq, tmp_path / "h.csv")
    lines = path.read_text().splitlines()
    cells = lines[3].split(",")
    cells[2] = "abc"  # wrist_x_mm
    lines[3] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(AnalysisError, match=r"line 4, column wrist_x_mm"):
        load_human(path)


def test_other_bad_files(tmp_path):
    (tmp_path / "a.txt").write_text("x")
    with pytest.raises(AnalysisError, match="unknown human-hand file type"):
        load_human(tmp_path / "a.txt")
    with pytest.raises(AnalysisError, match="does not exist"):
        load_human(tmp_path / "missing.csv")
    (tmp_path / "b.json").write_text(json.dumps({"frames": []}))
    with pytest.raises(AnalysisError, match='"keypoints"'):
        load_human(tmp_path / "b.json")
    (tmp_path / "c.json").write_text("{not json")
    with pytest.raises(AnalysisError, match="not valid JSON"):
        load_human(tmp_path / "c.json")
    seq = generate_human_grasp(fps=10.0, seed=2)
    (tmp_path / "d.json").write_text(
        json.dumps({"keypoints": seq.keypoints.tolist(), "time_s": [0.0] * seq.n_frames})
    )
    with pytest.raises(AnalysisError, match="increasing"):
        load_human(tmp_path / "d.json")


def test_generator_is_plausible_and_deterministic():
    seq = generate_human_grasp(fps=30.0, seed=5, noise_mm=0.0)
    again = generate_human_grasp(fps=30.0, seed=5, noise_mm=0.0)
    np.testing.assert_array_equal(seq.keypoints, again.keypoints)
    bend = seq.bending_deg()
    rest = seq.time_s < 1.0
    held = (seq.time_s > 4.0) & (seq.time_s < 8.0)
    for f in HUMAN_FINGERS:
        assert bend[f][held].mean() > bend[f][rest].mean() + 30.0, f
        assert bend[f][-1] < bend[f][held].mean() - 30.0, f  # released
    # Full closure of the index: PIP 85° + DIP 55° (the generator's table) = 140°.
    assert bend["index"][held].max() == pytest.approx(140.0, abs=0.5)
    # Resting flexion: 12° + 6° = 18°.
    assert bend["index"][0] == pytest.approx(18.0, abs=0.5)


def test_generated_human_for_a_run_has_its_stages(tmp_path):
    from analysis.human import generate_human_for_run
    from sim.synthetic_run import write_synthetic_run

    run = write_synthetic_run(tmp_path / "run", duration_s=9.0, rrd=False)
    seq = generate_human_for_run(run, fps=20.0)
    stages = seq.stages()
    assert [s.name for s in stages] == ["rest", "grasp", "hold", "bidirectional", "release"]
    assert stages[1].start_s == pytest.approx(1.0) and stages[-1].start_s == pytest.approx(8.0)


def test_json_list_of_frames(tmp_path):
    seq = generate_human_grasp(fps=10.0, seed=2)
    frames = [
        {"time_s": float(t), "stage": str(st), "keypoints": kp.tolist()}
        for t, st, kp in zip(seq.time_s, seq.stage, seq.keypoints, strict=True)
    ]
    (tmp_path / "frames.json").write_text(json.dumps(frames))
    back = load_human(tmp_path / "frames.json")
    np.testing.assert_allclose(back.keypoints, seq.keypoints)
    assert [s.name for s in back.stages()] == [s.name for s in seq.stages()]
    (tmp_path / "bad.json").write_text(json.dumps([{"kp": []}]))
    with pytest.raises(AnalysisError, match="list of per-frame"):
        load_human(tmp_path / "bad.json")
