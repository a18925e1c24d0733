"""PX4 flight logs: reading (pyulog), phases and control metrics, the side-by-side report."""

from designer.flightlog.metrics import LogMetrics, compute_metrics
from designer.flightlog.reading import FlightLog, LogError, read_ulog

__all__ = ["FlightLog", "LogError", "LogMetrics", "compute_metrics", "read_ulog"]
