"""ULog flight logs as PX4 writes them (docs/ulog.md): the encoding (writer), the topics and
their fields (topics), and the per-flight logger (logger)."""
