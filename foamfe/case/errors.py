"""The one exception every case-file problem becomes."""

from __future__ import annotations


class CaseError(Exception):
    """Invalid case input, reported as one line naming the file and the field.

    ``str(e)`` is ``"<file>: <field>: <what is wrong>; allowed: <what is allowed>"``.

    Attributes
    ----------
    file : the case file (or ``"<string>"``, ``"<command line>"``).
    field : dotted path of the offending key, e.g. ``"mesh.size"`` or
        ``"boundary.1.uz"`` (arrays of tables are indexed from 0, as in ``--set``).
    message : what is wrong.
    allowed : what would be accepted.
    """

    def __init__(self, file: object, field: str, message: str, allowed: str = "") -> None:
        self.file = str(file)
        self.field = field
        self.message = message
        self.allowed = allowed
        super().__init__(self.file, field, message, allowed)

    def __str__(self) -> str:
        text = f"{self.file}: {self.field}: {self.message}"
        if self.allowed:
            text += f"; allowed: {self.allowed}"
        return " ".join(text.split("\n"))


class Invalid(Exception):
    """Raised by a value checker; the reader adds the file and the field."""

    def __init__(self, message: str, allowed: str) -> None:
        super().__init__(message)
        self.message = message
        self.allowed = allowed
