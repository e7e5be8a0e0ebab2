"""Torch-free inference: scenes in, ONNX Runtime, depth and confidence maps out."""
