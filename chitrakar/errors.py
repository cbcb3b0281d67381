"""Errors a user can cause and fix; the CLI prints them as one line and exits with their status.

Exit statuses (``chitrakar --help`` and the README list them): 2 for usage and input errors
(nothing was done), 3 for a robot, plotter, camera or network failure at run time, 4 for a
drawing that was interrupted (Ctrl-C, SIGTERM, SIGHUP) and stopped.
"""

from __future__ import annotations

#: Exit status of a usage or input error.
EXIT_USAGE = 2
#: Exit status of a robot, camera or network failure.
EXIT_DEVICE = 3
#: Exit status of a drawing interrupted by a signal (the robot was stopped).
EXIT_INTERRUPTED = 4


class ChitrakarError(Exception):
    """Base class for problems with the user's input (bad photo, impossible parameters)."""

    #: The command line's exit status for this error.
    exit_code: int = EXIT_USAGE


class InputImageError(ChitrakarError):
    """The photo is missing, unreadable, truncated or too small."""


class SegmentationError(ChitrakarError):
    """The segmenter found no person, or could not run."""


class ParameterError(ChitrakarError):
    """A parameter is out of range or impossible for this image."""


class GeometryError(ChitrakarError):
    """The points admit no simple closed curve (fewer than 3 unique points, or all collinear)."""


class DeviceError(ChitrakarError):
    """A robot, camera or network failure at run time (exit status 3)."""

    exit_code = EXIT_DEVICE


class RobotError(DeviceError):
    """The robot controller could not be reached, refused the program, or stopped."""


class DrawingInterrupted(ChitrakarError):
    """A drawing was interrupted by the user (a signal) and the robot was stopped (exit 4)."""

    exit_code = EXIT_INTERRUPTED


class ReachabilityError(ChitrakarError):
    """A pose of the drawing is outside the sheet or cannot be reached by the arm."""

    #: Index of the offending pose in the path checked, when one is to blame.
    point: int | None = None


class ConfigError(ChitrakarError):
    """The robot / sheet configuration is malformed or inconsistent."""


class OutputError(ChitrakarError):
    """An output file or folder cannot be written (no permission, disk full, read-only, busy).

    ``reason`` is the why alone (``"No space left on device"``), for callers that word the
    message themselves.
    """

    def __init__(self, message: str, reason: str | None = None) -> None:
        super().__init__(message)
        self.reason = reason or message


class MissingDependencyError(ChitrakarError):
    """An optional part is not installed here: an extra (PyTorch), or model weights."""


class CameraError(DeviceError):
    """The camera cannot be reached, refused us, or sent something that is not a photo."""


class CameraSpecError(CameraError):
    """The camera given is not one we can open: malformed, or its support is not installed."""

    exit_code = EXIT_USAGE
