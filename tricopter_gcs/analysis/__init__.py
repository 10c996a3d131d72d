"""ULog analysis: ``ulog_loader`` is the only module that imports pyulog; the rest is pure."""
