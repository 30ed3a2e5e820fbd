"""Reading the user's text files (CSV, JSON, survey text formats): UTF-8 or a clear error.

Every text input goes through :func:`read_text`, so that a file in another encoding, a
folder given for a file, or an unreadable file is one SurveyError naming the file, the line
of the first byte that is not UTF-8 and the fix, never a traceback.
"""

from __future__ import annotations

import os

from .errors import SurveyError


def read_text(path, what: str, hint: str | None = None, fallback: str | None = None) -> str:
    """The text of ``path`` (UTF-8, a leading byte-order mark dropped). ``what`` names the
    file in messages ("the control point file"), ``hint`` says what it should hold;
    ``fallback``: an encoding to decode with when the file is not UTF-8 (Bundler's lists,
    written by Windows tools in latin-1), instead of refusing it."""
    path = os.fspath(path)
    try:
        with open(path, "rb") as f:
            data = f.read()
    except FileNotFoundError:
        raise SurveyError(f"{what} does not exist.", path, hint=hint) from None
    except IsADirectoryError:
        raise SurveyError(f"this is a folder, not {what}.", path, hint=hint) from None
    except OSError as e:
        raise SurveyError(f"cannot read {what} ({e.strerror or e}).", path,
                          hint="Check that it exists and that you may read it.") from None
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        if fallback:
            return data.decode(fallback)
        line = data.count(b"\n", 0, e.start) + 1
        raise SurveyError(f"{what} is not UTF-8 text (byte 0x{data[e.start]:02x} at offset "
                          f"{e.start}).", path, line,
                          hint="Save it as UTF-8 (a spreadsheet's 'CSV UTF-8')."
                               + (f" {hint}" if hint else "")) from None
