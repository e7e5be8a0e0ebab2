"""Torch-free evaluation: point-cloud accuracy/completeness/F-score and depth-map errors.

Plain functions over NumPy arrays (file reading lives in :mod:`pvamvs.evaluation.io`):

* :func:`cloud_metrics` - generic accuracy / completeness / precision / recall / F-score
  (``thresholds=``: also precision/recall/F against the distance threshold, :func:`threshold_curve`)
* :func:`dtu_metrics` - the same with the official DTU script's thinning, masks and outliers
* :func:`tanks_metrics` - Tanks and Temples crop, alignment and voxel down-sampling
* :func:`depth_map_errors`, :func:`combine_depth_errors` - depth-map error per view / pooled
"""
from pvamvs.evaluation.depthmaps import DEPTH_KEYS, combine_depth_errors, depth_map_errors
from pvamvs.evaluation.dtu import ObsMask, dtu_metrics
from pvamvs.evaluation.pointcloud import (
    METRIC_KEYS,
    EmptyCloudError,
    cloud_metrics,
    curve_thresholds,
    distance_metrics,
    nearest_distances,
    threshold_curve,
)
from pvamvs.evaluation.tanks import CropVolume, tanks_metrics

__all__ = [
    "DEPTH_KEYS",
    "METRIC_KEYS",
    "CropVolume",
    "EmptyCloudError",
    "ObsMask",
    "cloud_metrics",
    "combine_depth_errors",
    "curve_thresholds",
    "depth_map_errors",
    "distance_metrics",
    "dtu_metrics",
    "nearest_distances",
    "tanks_metrics",
    "threshold_curve",
]
