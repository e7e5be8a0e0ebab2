"""Torch-free synthetic multi-view scenes with exact depth, for training, tests and the demo."""
