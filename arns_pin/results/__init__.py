"""Results: metrics, figures, reports and the meshcat viewer (figures and viewer load lazily)."""

from .metrics import base_attitude, compute_metrics, relative_errors

__all__ = ["base_attitude", "compute_metrics", "relative_errors"]
