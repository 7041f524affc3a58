"""User-facing errors.

A `UserError` is a problem with the user's input (a file, a field, a topic, a parameter), not a bug.
The command line prints its message as one line and exits non-zero, with no traceback; the app shows
it in the page. The message must name the file, field or topic and say what was expected.
"""


class UserError(Exception):
    """Bad input from the user: the message names what and where, and what was expected."""


class BadMessage(UserError):
    """One message in a log that cannot be used (a non-finite field, a zero quaternion, a schema that does
    not match its type). The message names the topic, the stamp and the field. A reader skips and counts it
    (`LogReader.skipped`) and the replay goes on: one bad message in an hour-long log must not end it."""
