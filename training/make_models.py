"""``make models``: render the training set, train both models, export them to ONNX with model cards.

    python -m training.make_models [--frames 560] [--size 128] [--tip-epochs 8] [--seg-epochs 8]
                                          [--seg-stride 2] [--seg-head shuffle|bilinear]
                                          [--only tips|boundary|tips-card] [--out DIR]

Writes ``vision/models/fingertips.onnx``, ``vision/models/boundary.onnx`` and a model card (``.md``)
beside each. PyTorch runs on one thread (the rig's machines, and CI, are small); the whole run takes
about a quarter of an hour on one core.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np
import torch

from kinematics.names import FINGERS
from training import dataset
from training.nets import BoundaryUNet, TipNet
from training.train import (
    TIP_SIGMA,
    export_onnx,
    predict,
    seg_metrics,
    tip_metrics,
    train_tipnet,
    train_unet,
)
from vision.learned.preprocess import to_input

MODELS_DIR = Path(__file__).resolve().parent.parent / "vision" / "models"


def _card(title: str, body: list[str]) -> str:
    return "\n".join([f"# {title}", "", *body, ""])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m training.make_models", description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=560, help="rendered frames (5 view crops each)")
    ap.add_argument("--size", type=int, default=128, help="model input size S (views are resized to S×S)")
    ap.add_argument("--tip-epochs", type=int, default=8)
    ap.add_argument("--seg-epochs", type=int, default=8)
    ap.add_argument(
        "--seg-stride",
        type=int,
        choices=[1, 2],
        default=2,
        help="stride of the boundary U-Net's last level (2: no full-resolution convolutions; half the run time)",
    )
    ap.add_argument(
        "--seg-head",
        choices=["shuffle", "bilinear"],
        default="bilinear",
        help="at stride 2: the S/2 logits read bilinearly (shipped), or sub-pixel logits by depth-to-space "
        "(output S × S; tried: no better at the fingertips, a fifth slower)",
    )
    ap.add_argument(
        "--only",
        choices=["tips", "boundary", "tips-card"],
        default=None,
        help="make one of the two models (tips-card: re-score the shipped fingertips.onnx, rewrite its card)",
    )
    ap.add_argument("--seed", type=int, default=dataset.TRAIN_SEED)
    ap.add_argument("--out", type=Path, default=MODELS_DIR)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    torch.set_num_interop_threads(1)
    args.out.mkdir(parents=True, exist_ok=True)
    command = " ".join(["python -m training.make_models", *(argv if argv is not None else sys.argv[1:])])

    t0 = time.perf_counter()
    print(f"rendering {args.frames} frames (seed {args.seed}) ...", flush=True)
    data = dataset.build(args.frames, args.size, args.seed, progress=True)
    train, val = dataset.split(data)
    t_data = time.perf_counter() - t0
    print(f"  {len(train)} training crops, {len(val)} held-out crops ({t_data:.0f} s)", flush=True)
    env = f"torch {torch.__version__}, 1 thread, {platform.machine()}"
    data_line = (
        f"- Data: {len(data)} view crops from {args.frames} frames rendered by `sim.render.Renderer` "
        f"(simulated rig, `examples/calib/sim.toml`), poses `HandModel.random_config`, a random bottle in "
        f"half of the frames, seed {args.seed} (evaluation uses other seeds); per-crop domain randomisation "
        "(`training.augment`: random backgrounds, bubbles, lighting gain and colour cast, turbidity, "
        f"gamma, blur, sensor noise). Split by frame: {len(train)} training, {len(val)} held-out crops."
    )

    common = [
        data_line,
        f"- Training: PyTorch CPU ({env}); rendering the data set took {t_data:.0f} s.",
        f"- Made by: `{command}` (or `make models`).",
        "- Runtime: `vision.learned.detector.LearnedDetector` (onnxruntime, 1 intra-op and 1 inter-op thread).",
    ]
    meta_path = args.out / "training.json"
    meta = json.loads(meta_path.read_text()) if meta_path.is_file() else {}
    meta.update({"frames": args.frames, "crops": len(data), "data_seconds": t_data, "command": command})
    if args.only in (None, "tips", "tips-card"):
        meta["tips"] = _make_tips(args, train, val, common)
    if args.only in (None, "boundary"):
        meta["boundary"] = _make_boundary(args, train, val, common)
    meta["seconds"] = time.perf_counter() - t0
    meta_path.write_text(json.dumps(meta, indent=2) + "\n")
    print(f"done in {meta['seconds'] / 60:.1f} min", flush=True)
    return 0


def common_command(common: list[str]) -> str:
    """The command quoted in the "- Made by:" line of ``common``."""
    line = next(ln for ln in common if ln.startswith("- Made by:"))
    return line.split("`")[1]


def _make_tips(
    args: argparse.Namespace, train: dataset.CropSet, val: dataset.CropSet, common: list[str]
) -> dict:
    tip_path = args.out / "fingertips.onnx"
    card = args.out / "fingertips.md"
    if args.only == "tips-card":  # re-score the shipped model through onnxruntime; keep how it was trained
        from vision.learned.runtime import OnnxModel  # lazy: onnxruntime only to re-score

        model = OnnxModel(tip_path)
        outputs = np.concatenate(
            [model.run({"image": to_input(val.images[i : i + 32])})[0] for i in range(0, len(val), 32)]
        )
        tm = tip_metrics(outputs, val)
        print(f"  held-out: {json.dumps(tm)}", flush=True)
        old = card.read_text().splitlines() if card.is_file() else []
        kept = [ln for ln in old if ln.startswith(("- Size:", "- Epochs:", "- Made by:"))]
        rescored = [ln for ln in common if not ln.startswith("- Made by:")] + [
            f"- Held-out metrics re-scored through onnxruntime by: `{common_command(common)}`."
        ]
        _tips_card(args, card, tm, kept or ["- Size, epochs: not recorded."], rescored)
        return {**tm, "rescored_by": common_command(common)}
    tip = TipNet()
    print("training the fingertip keypoint net ...", flush=True)
    tlog = train_tipnet(tip, train, args.tip_epochs, args.seed)
    tm = tip_metrics(predict(tip, val.images), val)
    print(f"  held-out: {json.dumps(tm)}", flush=True)
    tip_meta = {
        "softhand.kind": "fingertips",
        "softhand.input_size": str(args.size),
        "softhand.stride": "4",
        "softhand.channels": "heat_F1,heat_F2,heat_F3,heat_F4,heat_F5,heat_F6,offset_x,offset_y",
        "softhand.preprocess": "view crop (mirror undone), INTER_AREA resize to SxS, RGB, /255",
    }
    export_onnx(tip, str(tip_path), args.size, tip_meta)
    n_tip = sum(p.numel() for p in tip.parameters())
    trained = [
        f"- Size: {n_tip} parameters, {tip_path.stat().st_size / 1e6:.2f} MB.",
        f"- Epochs: {args.tip_epochs} (batch 16, AdamW, one-cycle lr 3e-3), focal loss on Gaussian "
        f"targets (σ = {TIP_SIGMA} cell) + L1 offsets; {tlog.seconds:.0f} s; "
        f"final loss {tlog.losses[-1]:.4f}.",
    ]
    _tips_card(args, card, tm, trained, common)
    return {**tm, "seconds": tlog.seconds, "epochs": args.tip_epochs, "command": common_command(common)}


def _tips_card(
    args: argparse.Namespace, card: Path, tm: dict[str, float], trained: list[str], common: list[str]
) -> None:
    card.write_text(
        _card(
            "fingertips.onnx — fingertip keypoint network",
            [
                "Six labelled fingertip keypoints per view (F1..F6), as heatmaps at stride 4 with a sub-cell "
                "offset field (CenterNet-style).",
                "",
                f"- Input `image` (N, 3, {args.size}, {args.size}) float32, RGB 0..1: one mirror view, its flip "
                "undone, area-resized (`vision.learned.preprocess`).",
                f"- Output `output` (N, 8, {args.size // 4}, {args.size // 4}): channels 0..5 heatmap logits "
                "of F1..F6, 6..7 offset (x, y) of the tip centre from the cell centre, in cells.",
                *trained,
                *common,
                "",
                "## Held-out metrics (model resolution)",
                "",
                f"- recall of visible tips (a local peak ≥ 0.2 of the strongest channel within 1.5 cells): "
                f"{tm['recall']:.3f}",
                f"- false detections per crop: {tm['false_per_crop']:.3f}",
                f"- share of found tips whose strongest channel names the right finger: {tm['named_right']:.3f} "
                "(the detector does not rely on it: the transmitter labels tips by the hand's geometry)",
                f"- median keypoint error: {tm['median_error_cells']:.3f} cells "
                f"(one cell ≈ {4 * 424 / args.size:.1f} view pixels ≈ {4 * 424 / args.size * 0.48:.1f} mm "
                "in the top view; the detector refines each centre at full resolution).",
                "",
                "Accuracy in 3D: `softhand eval-vision --detector learned [--hard]`.",
            ],
        )
    )


def _make_boundary(
    args: argparse.Namespace, train: dataset.CropSet, val: dataset.CropSet, common: list[str]
) -> dict:
    seg = BoundaryUNet(stride=args.seg_stride, shuffle=args.seg_head == "shuffle")
    coarse = args.seg_stride > 1 and args.seg_head == "bilinear"
    print("training the boundary U-Net ...", flush=True)
    slog = train_unet(seg, train, args.seg_epochs, args.seed)
    sm = seg_metrics(seg, val)
    print(f"  held-out: {json.dumps(sm)}", flush=True)
    seg_meta = {
        "softhand.kind": "boundary",
        "softhand.input_size": str(args.size),
        "softhand.classes": "background,F1,F2,F3,F4,F5,F6,palm",
        "softhand.channels": "class logits 0..7 (softmax), ball logit 8 (sigmoid)",
        "softhand.output_stride": str(args.seg_stride if coarse else 1),
        "softhand.preprocess": "view crop (mirror undone), INTER_AREA resize to SxS, RGB, /255",
    }
    seg_path = args.out / "boundary.onnx"
    export_onnx(seg, str(seg_path), args.size, seg_meta)
    n_seg = sum(p.numel() for p in seg.parameters())
    out = args.size // args.seg_stride if coarse else args.size

    (args.out / "boundary.md").write_text(
        _card(
            "boundary.onnx — finger-boundary U-Net",
            [
                "Per-pixel finger segmentation of one view: which finger (F1..F6) or the palm each pixel "
                "shows, and whether it is a fingertip ball. The fingers' side boundaries are the edges of "
                "their masks.",
                "",
                f"- Input `image` (N, 3, {args.size}, {args.size}) float32, RGB 0..1 (as fingertips.onnx).",
                f"- Output `output` (N, 9, {out}, {out}): channels 0..7 logits of background, "
                "F1..F6, palm (softmax); channel 8 the fingertip-ball logit (sigmoid)"
                + (
                    f"; at S/{args.seg_stride}: the detector (and the training loss) reads the logits "
                    "bilinearly interpolated to the view's resolution."
                    if coarse
                    else "."
                ),
                "- Layers: encoder to S/16, skip connections, nearest upsampling"
                + (
                    "; no full-resolution level: the input goes into a stride-2 convolution, and the head "
                    "gives each S/2 cell the logits of its 2 × 2 pixels (1×1 convolution, depth-to-space)."
                    if args.seg_stride > 1 and not coarse
                    else (
                        "; no full-resolution level: the input goes into a stride-2 convolution and the "
                        "head sits at S/2 (half the run time of a full-resolution U-Net on a CPU; "
                        "`benchmarks/bench_learned.py`)."
                        if coarse
                        else "; full-resolution first and last levels."
                    )
                ),
                "- Targets: the renderer's labels as seen through the bottle's translucent wall "
                "(`evaluation.truth`), area-resized.",
                f"- Size: {n_seg} parameters, {seg_path.stat().st_size / 1e6:.2f} MB.",
                f"- Epochs: {args.seg_epochs} (batch 16, AdamW, one-cycle lr 3e-3), weighted cross-entropy + "
                f"ball BCE; {slog.seconds:.0f} s; final loss {slog.losses[-1]:.4f}.",
                *common,
                "",
                "## Held-out metrics (at the model's input resolution, S × S)",
                "",
                *[f"- IoU {f}: {sm[f'iou_{f}']:.3f}" for f in FINGERS],
                f"- IoU of the fingertip balls: {sm['iou_ball']:.3f}",
                "",
                "Full-resolution IoU per finger: `softhand eval-vision --detector learned [--hard]`.",
                *(
                    [
                        "",
                        "Known limitation: at S/2 the finger masks' sides are coarser than a "
                        "full-resolution U-Net's; the thumbs' tip directions suffer most (their bending "
                        "error's tail about doubles against the full-resolution model of 2026-12; per "
                        "finger: `softhand eval-vision --detector learned --hard`).",
                    ]
                    if coarse
                    else []
                ),
            ],
        )
    )
    return {**sm, "seconds": slog.seconds, "epochs": args.seg_epochs, "command": common_command(common)}


if __name__ == "__main__":
    raise SystemExit(main())
