"""The shipped ONNX models of the learned detectors and their model cards (made by ``make models``)."""
