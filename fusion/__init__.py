"""Torch-free depth-map aggregation, filtering and point-cloud fusion."""
