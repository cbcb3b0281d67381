"""Errors a user can cause and fix; the CLI prints them as one line and exits with their status.

Exit statuses (``chitrakar --help`` and the README list them): 2 for usage and input errors
(nothing was done), 3 for a robot, plotter, camera or network failure at run time, 4 for a
drawing that was interrupted (Ctrl-C, SIGTERM, SIGHUP) or could not keep its state, and
stopped.
"""

from __future__ import annotations

from collections.abc import Callable

#: Exit status of a usage or input error.
EXIT_USAGE = 2
#: Exit status of a robot, camera or network failure.
EXIT_DEVICE = 3
#: Exit status of a drawing interrupted by a signal (the robot was stopped).
EXIT_INTERRUPTED = 4


def param_word(param: str) -> str:
    """How library messages name a parameter: ``size_mm`` is ``size``, ``max_size`` ``max size``.

    >>> param_word("size_mm"), param_word("max_size"), param_word("person")
    ('size', 'max size', 'person')
    """
    return param.removesuffix("_mm").replace("_", " ")


class _Names:
    """The ``{param}`` fields of an advice (``str.format_map``), each named by ``name``."""

    def __init__(self, name: Callable[[str], str]) -> None:
        self._name = name

    def __getitem__(self, key: str) -> str:
        return self._name(key)


class ChitrakarError(Exception):
    """Base class for problems with the user's input (bad photo, impossible parameters).

    An error about one parameter says which in ``param`` (a field of
    :class:`chitrakar.params.PortraitParams` such as ``"size_mm"``, or a command's own option
    such as ``"variants"``); its message then starts with the parameter's plain name
    (:func:`param_word`: ``"size must be between 10 mm and 5 m, got 3.0 mm"``), which each
    front end replaces with its own (:meth:`render`: the command line's flag, the Studio's
    label). ``advice`` is what to do next, for the command line, its ``{param}`` fields named
    the same way (``"use {segmenter} none to keep all"``); the Studio shows its own hints
    instead. No library message names a command-line flag.
    """

    #: The command line's exit status for this error.
    exit_code: int = EXIT_USAGE
    #: The parameter the message is about, if one is.
    param: str | None = None
    #: What to do about it, with ``{param}`` fields (``str.format`` syntax), if anything.
    advice: str | None = None

    def __init__(self, *args: object, param: str | None = None, advice: str | None = None) -> None:
        super().__init__(*args)
        if param is not None:
            self.param = param
        if advice is not None:
            self.advice = advice

    def __str__(self) -> str:
        return self.render()

    def render(self, name: Callable[[str], str] = param_word, *, advice: bool = True) -> str:
        """The message with every parameter called ``name(param)`` (a flag, a label), and the
        advice unless ``advice`` is false (pickled and unpickled errors keep both)."""
        text = super().__str__()
        if self.param is not None:
            word = param_word(self.param)
            if text.startswith(word) and text[len(word) : len(word) + 1] in ("", " ", ":"):
                text = name(self.param) + text[len(word) :]
        if advice and self.advice:
            text += "; " + self.advice.format_map(_Names(name))
        return text


class InputImageError(ChitrakarError):
    """The photo is missing, unreadable, truncated or too small."""


class SegmentationError(ChitrakarError):
    """The segmenter found no person, or could not run."""


class NoFaceError(SegmentationError):
    """The photo shows no face, and a portrait was asked for (a cup or a cat is not a sitter)."""


class ParameterError(ChitrakarError):
    """A parameter is out of range or impossible for this image (``param`` says which)."""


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
