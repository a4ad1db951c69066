"""onnxruntime sessions for the learned detectors: explicit threads, checked inputs and outputs.

Every session runs on the CPU with one intra-op and one inter-op thread (sequential execution): the
reconstruction runs beside the control loop and the camera on a small machine, and a session that
grabbed every core would starve them. Models are checked when loaded, and a model whose inputs or
outputs do not have the layout its adapter expects is refused with :class:`ModelError`, naming the
file, the tensor and both shapes.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import onnxruntime as ort

from vision.errors import VisionError

Dim = int | str | None  # a fixed size, a symbolic name, or unknown


class ModelError(VisionError):
    """An ONNX model that cannot be used: missing, unreadable, or with tensors of the wrong layout."""


@dataclass(frozen=True)
class TensorInfo:
    """A graph input or output: its ``name``, ``shape`` (fixed ints, symbolic names or None) and ``dtype``."""

    name: str
    shape: tuple[Dim, ...]
    dtype: str

    def describe(self) -> str:
        dims = ", ".join("?" if d is None else str(d) for d in self.shape)
        return f"'{self.name}' {self.dtype} [{dims}]"


def session_options() -> ort.SessionOptions:
    """CPU options: 1 intra-op thread, 1 inter-op thread, sequential execution, all graph optimisations."""
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    so.log_severity_level = 3  # errors only: unused initialisers of hand-made graphs are not news
    return so


_DTYPES = {
    "tensor(float)": "float32",
    "tensor(double)": "float64",
    "tensor(float16)": "float16",
    "tensor(int64)": "int64",
    "tensor(int32)": "int32",
    "tensor(uint8)": "uint8",
    "tensor(bool)": "bool",
}


def _info(arg: ort.NodeArg) -> TensorInfo:
    shape = tuple(d if isinstance(d, int | str) else None for d in (arg.shape or ()))
    return TensorInfo(arg.name, shape, _DTYPES.get(arg.type, arg.type))


class OnnxModel:
    """One ONNX model on an onnxruntime CPU session (see :func:`session_options`)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise ModelError(f"{self.path}: ONNX model not found; run `make models` or give the right path")
        try:
            self.session = ort.InferenceSession(
                str(self.path), sess_options=session_options(), providers=["CPUExecutionProvider"]
            )
        except Exception as exc:  # onnxruntime raises its own exception types for every kind of bad file
            raise ModelError(f"{self.path}: onnxruntime cannot load this model: {exc}") from None
        self.inputs = [_info(a) for a in self.session.get_inputs()]
        self.outputs = [_info(a) for a in self.session.get_outputs()]
        self.metadata: dict[str, str] = dict(self.session.get_modelmeta().custom_metadata_map)

    @property
    def name(self) -> str:
        return self.path.name

    def fail(self, what: str) -> ModelError:
        """A :class:`ModelError` about this model, listing its tensors so the user sees what it has."""
        ins = ", ".join(t.describe() for t in self.inputs)
        outs = ", ".join(t.describe() for t in self.outputs)
        return ModelError(f"{self.path}: {what} (the model has inputs {ins}; outputs {outs})")

    def expect_io(self, n_inputs: int, n_outputs: int, layout: str) -> None:
        """Raise unless the model has ``n_inputs`` inputs and ``n_outputs`` outputs (``layout`` names them)."""
        if len(self.inputs) != n_inputs or len(self.outputs) != n_outputs:
            raise self.fail(
                f"expected {n_inputs} input(s) and {n_outputs} output(s) for {layout}, "
                f"found {len(self.inputs)} and {len(self.outputs)}"
            )

    def expect_shape(self, tensor: TensorInfo, expected: tuple[Dim, ...], meaning: str) -> None:
        """Raise unless ``tensor`` has the rank of ``expected`` and its fixed dims (ints in ``expected``)."""
        ok = len(tensor.shape) == len(expected) and all(
            not isinstance(e, int) or not isinstance(d, int) or d == e
            for d, e in zip(tensor.shape, expected, strict=True)
        )
        if not ok:
            want = ", ".join(str(e) if isinstance(e, int) else (e or "?") for e in expected)
            raise self.fail(f"tensor {tensor.describe()} should be [{want}] ({meaning})")

    def run(self, feeds: dict[str, np.ndarray]) -> list[np.ndarray]:
        """Run the model; a feed that does not fit an input, or a failure inside, raises :class:`ModelError`."""
        for t in self.inputs:
            if t.name not in feeds:
                raise self.fail(f"no value given for input '{t.name}'")
            a = feeds[t.name]
            fixed_ok = a.ndim == len(t.shape) and all(
                not isinstance(d, int) or d == s for d, s in zip(t.shape, a.shape, strict=True)
            )
            if not fixed_ok:
                raise self.fail(f"input {t.describe()} was fed an array of shape {list(a.shape)}")
        try:
            return list(self.session.run(None, feeds))
        except Exception as exc:  # shape errors deep in the graph come back as onnxruntime exceptions
            raise self.fail(f"inference failed: {exc}") from None

    def check_output(self, index: int, value: np.ndarray, expected: tuple[Dim, ...], meaning: str) -> None:
        """Raise unless a produced output has the rank and fixed dims of ``expected`` (checked at run time,
        since exports often leave output dims symbolic)."""
        ok = value.ndim == len(expected) and all(
            not isinstance(e, int) or s == e for s, e in zip(value.shape, expected, strict=True)
        )
        if not ok:
            want = ", ".join(str(e) if isinstance(e, int) else (e or "?") for e in expected)
            raise self.fail(
                f"output '{self.outputs[index].name}' came out with shape {list(value.shape)}, "
                f"expected [{want}] ({meaning})"
            )
