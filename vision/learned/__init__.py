"""Learned detectors: fingertip keypoints and finger-boundary segmentation as ONNX models on onnxruntime.

The shipped models live in :mod:`vision.models` (made by ``make models``, :mod:`training`); the
runtime needs only onnxruntime and OpenCV.
"""
