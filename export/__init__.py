"""Checkpoint to ONNX export (needs the ``export`` extra: torch, onnx)."""
