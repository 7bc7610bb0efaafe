"""The one exception type users see."""


class IkpipeError(Exception):
    """Bad input or an unmet precondition; the message says what was wrong and what to do.

    The CLI prints it to stderr and exits with code 2. Anything else escaping the
    library is a bug and keeps its traceback.
    """
