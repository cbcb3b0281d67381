"""Loading and running the bundled LiteRT (TensorFlow Lite) models: segmenter and face models.

One loader for every ``.tflite`` file in :mod:`chitrakar.models`, so a missing runtime or a
damaged model reads the same whichever model it is.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from importlib import resources
from typing import Any

import numpy as np

from ..errors import SegmentationError


def load_interpreter(file: str, num_threads: int, *, what: str, advice: str | None = None) -> Any:
    """A ready LiteRT interpreter for ``chitrakar/models/<file>``.

    Parameters
    ----------
    file : str
        The model's file name in :mod:`chitrakar.models`.
    num_threads : int
        Interpreter threads.
    what : str
        What needs it, for the messages ("the face models").
    advice : str, optional
        What else to do when the runtime is missing, besides installing it (the error's
        ``advice``, with ``{param}`` fields).

    Raises
    ------
    SegmentationError
        The runtime is not installed, or the model cannot be loaded.
    """
    try:
        from ai_edge_litert.interpreter import Interpreter
    except ImportError as exc:  # pragma: no cover - depends on the platform's wheels
        raise SegmentationError(
            f"{what} need the ai-edge-litert package ({exc}): install it", advice=advice
        ) from None
    model = resources.files("chitrakar.models").joinpath(file)
    try:
        # the runtime prints an INFO line on stderr when it creates its XNNPACK delegate (which
        # the segmenter needs for its Convolution2DTransposeBias op); errors still raise
        with resources.as_file(model) as path, quiet_stderr():
            interpreter = Interpreter(model_path=str(path), num_threads=num_threads)
            interpreter.allocate_tensors()
    except (OSError, RuntimeError, ValueError) as exc:
        raise SegmentationError(f"the model {file} could not be loaded ({exc})") from None
    return interpreter


def invoke(interpreter: Any, index: int, tensor: np.ndarray) -> None:
    """Set the input tensor ``index`` and run the model; its errors become one line."""
    try:
        interpreter.set_tensor(index, tensor)
        interpreter.invoke()
    except (RuntimeError, ValueError) as exc:
        raise SegmentationError(f"the model could not run ({exc})") from None


@contextmanager
def quiet_stderr() -> Iterator[None]:
    """Silence file descriptor 2 (C-level logging) for the duration of the block."""
    try:
        saved = os.dup(2)
    except OSError:  # no stderr at all
        yield
        return
    try:
        with open(os.devnull, "wb") as devnull:
            os.dup2(devnull.fileno(), 2)
            yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
