"""Every exception type nfs_ros raises on purpose, in one module.

Catch these at I/O boundaries; anything else is a bug.
"""


class NfsError(Exception):
    """Base of every error nfs_ros raises deliberately."""


class ProtocolError(NfsError):
    """A device frame could not be parsed (bad checksum, bad length, bad field)."""


class TransportError(NfsError):
    """A serial port could not be opened, vanished, or timed out."""


class DeviceError(NfsError):
    """A device answered but refused or failed a command (stall, limit, timeout)."""


class EstimationError(NfsError):
    """The data cannot support a heading (too few positions, singular geometry, NaN)."""


class BagError(NfsError):
    """A bag is missing, truncated, lacks the needed topics, or has wrong types."""


class ConfigError(NfsError):
    """A parameter or a request is out of range or malformed."""


class FixAbortedError(NfsError):
    """A north-finding run stopped before a fix: a guard tripped, a device failed, a cancel."""
