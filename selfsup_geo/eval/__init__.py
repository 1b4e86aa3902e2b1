"""Evaluation: the metrics of the paper's Tables I (depth) and II (normals)."""

from .metrics import (DEPTH_METRICS, NORMAL_METRICS, angular_error_deg, compute_depth_metrics,
                      compute_normal_metrics)

__all__ = ["DEPTH_METRICS", "NORMAL_METRICS", "angular_error_deg", "compute_depth_metrics", "compute_normal_metrics"]
