"""Pre-processing shared by training and runtime, the seen-through-the-bottle truth, the data set."""

from __future__ import annotations

import numpy as np

from evaluation.truth import seen_labels
from kinematics import HandModel
from sim.render import LABEL_BOTTLE, Bottle, Realism, Renderer
from training.dataset import N_CLASSES, build, class_map, downscale_classes, split
from vision.calib import sim_calib
from vision.learned.preprocess import (
    area_tables,
    frame_batch,
    grid_to_view,
    resize_view,
    to_input,
    view_to_grid,
)


def test_grid_maps_round_trip_and_keep_axes_apart() -> None:
    rng = np.random.default_rng(0)
    xy = rng.uniform(0, 420, (50, 2))
    q = view_to_grid(xy, (424, 520), (32, 32))
    np.testing.assert_allclose(grid_to_view(q, (424, 520), (32, 32)), xy, atol=1e-9)
    # pixel-centre convention: the view's corner pixels' outer edges map to the grid's outer edges
    np.testing.assert_allclose(view_to_grid(np.array([-0.5, -0.5]), (424, 520), (32, 32)), [-0.5, -0.5])
    np.testing.assert_allclose(view_to_grid(np.array([423.5, 519.5]), (424, 520), (32, 32)), [31.5, 31.5])


def test_frame_batch_is_rgb_in_unit_range_with_the_mirror_undone() -> None:
    calib = sim_calib()
    frame = np.zeros((calib.height, calib.width, 3), np.uint8)
    view = calib.views["top"]  # flip = horizontal
    x, y, w, h = view.region
    frame[y : y + h, x : x + w // 2] = (255, 0, 0)  # blue on the left of the composite region
    names, batch = frame_batch(frame, calib, 64)
    assert batch.shape == (len(calib.views), 3, 64, 64) and batch.dtype == np.float32
    b = batch[names.index("top")]
    # mirror undone: the blue half is on the right of the view; RGB order: blue is channel 2
    assert b[2, :, -8:].mean() > 0.99 and b[2, :, :8].mean() < 0.01 and b[0].max() == 0.0
    assert to_input(np.full((4, 4, 3), 255, np.uint8)).max() == 1.0


def test_frame_batch_is_what_training_made_of_each_view_crop() -> None:
    """The compiled batch against OpenCV's INTER_AREA of the flipped crop (training's path), on noisy
    frames at the models' size and at a size whose scale is an integer on no axis."""
    calib = sim_calib()
    model = HandModel()
    renderer = Renderer(calib, model, Realism.noisy(), seed=3)
    rng = np.random.default_rng(3)
    for size in (128, 100):
        frame = renderer.render(model.random_config(rng), bottle=Bottle.random(rng)).image
        names, batch = frame_batch(frame, calib, size)
        ref = to_input(np.stack([resize_view(calib.views[n].crop(frame), size) for n in names]))
        levels = np.abs(batch - ref) * 255
        assert levels.max() <= 1.0 + 1e-4, "a grey level at most (a last-bit difference in a sum)"
        assert np.count_nonzero(levels > 0.5) <= 1e-3 * levels.size, "and rarely"


def test_area_tables_average_each_source_pixel_once() -> None:
    for src, dst in ((424, 128), (520, 128), (420, 100), (256, 128), (7, 7)):
        first, weights = area_tables(src, dst)
        assert np.allclose(weights.sum(axis=1), 1.0, atol=1e-6), "each output is a weighted mean"
        cover = np.zeros(src)
        for i in range(dst):
            taps = np.flatnonzero(weights[i])
            np.add.at(cover, first[i] + taps, weights[i, taps])
        assert np.allclose(cover, dst / src, atol=1e-5), "every source pixel weighs the same in all"


def test_fingers_behind_the_bottle_wall_count_as_seen() -> None:
    calib = sim_calib()
    model = HandModel()
    renderer = Renderer(calib, model, Realism.none(), seed=0)
    rng = np.random.default_rng(5)
    res = renderer.render(model.random_config(rng), bottle=Bottle(), labels=True)
    labels, visible = seen_labels(renderer, res)
    seen_more = 0
    for name in calib.views:
        wall = res.labels[name] == LABEL_BOTTLE
        assert not (labels[name] == LABEL_BOTTLE).any()  # the wall hides nothing
        seen_more += int(np.count_nonzero(wall & (labels[name] != 0)))
        assert (visible[name] >= res.tips_visible[name]).all()
    assert seen_more > 0  # the default bottle stands in front of some finger in some view


def test_small_data_set_has_consistent_targets() -> None:
    data = build(3, size=64, seed=7)
    assert len(data) == 15 and data.images.shape == (15, 64, 64, 3)
    assert data.classes.max() < N_CLASSES
    vis = data.tips[:, :, 2] > 0.5
    assert vis.sum() >= 40  # most tips visible in most views
    q = data.tips[vis][:, :2]
    assert (q > -1).all() and (q < 17).all()
    # a visible tip sits on ball pixels of the marker target
    k, i = np.argwhere(vis)[0]
    qx, qy = data.tips[k, i, :2]
    mx, my = int(np.rint((qx + 0.5) * 4 - 0.5)), int(np.rint((qy + 0.5) * 4 - 0.5))
    assert data.marker[k, my, mx] > 100
    train, val = split(data, 0.34)
    assert set(train.frame_of) | set(val.frame_of) == {0, 1, 2}
    assert not set(train.frame_of) & set(val.frame_of)


def test_class_downscale_keeps_the_majority() -> None:
    lab = np.zeros((8, 8), np.uint8)
    lab[:, :5] = 1  # LABEL_FINGER + 0 → class 1
    small = downscale_classes(class_map(lab), 2)
    assert small.tolist() == [[1, 0], [1, 0]]
