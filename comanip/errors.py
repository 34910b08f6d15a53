"""The one error every command turns into a single line and exit status 2.

A :class:`UserError` is about what the user gave (a config value, a data file, a checkpoint,
an export); its message names the key or the file and says what to do. Everything else is a
bug and keeps its traceback.
"""

from __future__ import annotations


class UserError(ValueError):
    """Bad input from the user; the message is one line that names where and what to do."""
