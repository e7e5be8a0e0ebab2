"""Torch-free evaluation: point-cloud accuracy/completeness/F-score and depth-map errors."""
