"""Errors a user can act on; the CLI prints their message without a traceback."""


class FailMakerError(Exception):
    """Base class: bad input or a failed run, with a message naming the problem."""


class ConfigError(FailMakerError):
    """A bad configuration value."""


class PlayerError(FailMakerError):
    """The player plug-in could not be loaded or misbehaved."""


class CheckpointError(FailMakerError):
    """A checkpoint or run folder is missing, truncated or not ours."""


class WorldError(FailMakerError):
    """The world plug-in could not be loaded, breaks the World contract or misbehaved."""
