"""Errors of the reasoning seam: each message is one line naming the query, the backend and what failed."""

from __future__ import annotations


class ReasonerError(RuntimeError):
    """A backend could not answer a query (HTTP error, retries exhausted, bad configuration)."""


class ReasonerTimeout(ReasonerError):
    """The per-query deadline passed before a valid answer arrived."""


class InvalidAnswer(ReasonerError):
    """Every answer the backend gave failed validation; the last one is kept for inspection."""

    def __init__(self, message: str, *, raw_text: str | None = None, validation_error: Exception | str | None = None):
        super().__init__(message)
        self.raw_text = raw_text
        self.validation_error = validation_error


class CacheMiss(ReasonerError):
    """Replay mode asked for an answer the response cache does not hold."""
