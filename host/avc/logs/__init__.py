"""SD log files (shared/avc/log_format.h): reading with damage reports, conversion."""

from .reader import LogFile, LogFormatError, read_log

__all__ = ["LogFile", "LogFormatError", "read_log"]
