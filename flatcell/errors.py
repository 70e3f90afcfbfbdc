"""Domain errors. The API maps each to one HTTP status; the CLI prints the message."""

from __future__ import annotations


class FlatcellError(Exception):
    """Base: the message is written for the person who sent the input."""

    status_code = 400

    def __init__(self, message: str) -> None:
        super().__init__(message)
        self.message = message


class InvalidInput(FlatcellError):
    status_code = 422


class TooLarge(FlatcellError):
    status_code = 413


class Forbidden(FlatcellError):
    """The caller's key may not do this (its role is not enough)."""

    status_code = 403


class NotFound(FlatcellError):
    status_code = 404


class Conflict(FlatcellError):
    status_code = 409
