"""The CAN side of gaitsync: protocol (DBC), bus URLs, the userspace hub, python-can plugin."""
