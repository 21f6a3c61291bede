"""File I/O: particle state files, diagnostics time series, ParaView field snapshots."""
from .fields import write_fields
from .state import FieldDiff, StateFileError, diff_states, format_diff, read_state, write_state
from .timeseries import TimeseriesWriter, read_timeseries

__all__ = ["FieldDiff", "StateFileError", "TimeseriesWriter", "diff_states", "format_diff",
           "read_state", "read_timeseries", "write_fields", "write_state"]
