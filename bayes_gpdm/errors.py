"""Exceptions raised by bayes_gpdm.

Every error a user can trigger with bad input is a :class:`BayesGPDMError`. Errors about a file
name the file and, where it makes sense, the line (or frame) and what was expected there.
"""

from __future__ import annotations

from pathlib import Path


class BayesGPDMError(Exception):
    """Base class of every error raised by bayes_gpdm for bad input or bad configuration."""


class MotionFileError(BayesGPDMError, ValueError):
    """A motion, skeleton or label file is malformed.

    Args:
        path: the file.
        message: what was wrong and what was expected.
        line: 1-based line number in the file, if known.
        frame: 0-based frame index, if the problem is tied to a frame.

    """

    def __init__(
        self,
        path: str | Path | None,
        message: str,
        *,
        line: int | None = None,
        frame: int | None = None,
    ):
        self.path = None if path is None else str(path)
        self.line = line
        self.frame = frame
        self.detail = message
        where = self.path or "<input>"
        if line is not None:
            where += f", line {line}"
        if frame is not None:
            where += f", frame {frame}"
        super().__init__(f"{where}: {message}")


class UnknownClipError(BayesGPDMError, KeyError):
    """A bundled clip name that does not exist."""

    def __str__(self) -> str:  # KeyError quotes its argument; keep the message readable
        return str(self.args[0])


class UnknownJointError(BayesGPDMError, KeyError):
    """A joint or end-effector name that is not in the skeleton."""

    def __str__(self) -> str:
        return str(self.args[0])


class EndEffectorNotFoundError(BayesGPDMError, LookupError):
    """No joint of the skeleton matches the usual names of a foot, toe or hand."""


class Float64Required(BayesGPDMError, RuntimeError):
    """JAX is running in float32; GP linear algebra in this library needs float64."""
