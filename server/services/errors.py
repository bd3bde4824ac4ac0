"""Domain errors. The app turns each into its HTTP status with an ``ErrorResponse`` (``detail``: the
message)."""

from __future__ import annotations


class ServiceError(Exception):
    status_code = 400

    def __init__(self, message: str) -> None:
        super().__init__(message)
        self.message = message


class NotFound(ServiceError):
    status_code = 404


class Conflict(ServiceError):
    status_code = 409


class Invalid(ServiceError):
    status_code = 422


class TooLarge(ServiceError):
    """An uploaded file over the upload limit."""

    status_code = 413


class Throttled(ServiceError):
    """Too many failed logins: refused until ``retry_after`` seconds have passed."""

    status_code = 429

    def __init__(self, message: str, retry_after: int) -> None:
        super().__init__(message)
        self.retry_after = retry_after
