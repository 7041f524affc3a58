"""User-facing errors.

A `UserError` is a problem with the user's input (a file, a field, a topic, a parameter), not a bug.
The command line prints its message as one line and exits non-zero, with no traceback; the app shows
it in the page. The message must name the file, field or topic and say what was expected.
"""


class UserError(Exception):
    """Bad input from the user: the message names what and where, and what was expected."""
