"""Errors a user can cause, as opposed to internal faults.

A :class:`UserError` carries one sentence that names what was wrong and where (a file and a field,
an option, an address). The command line prints that sentence and exits with status 2, without a
traceback. Anything else is an internal fault and is allowed to raise.
"""


class UserError(Exception):
    """A problem with the user's input: a bad file, value, option or address.

    Parameters
    ----------
    message : str
        One sentence naming what is wrong and where.
    exit_code : int, optional
        Process exit status the CLI uses for this error (default 2).
    """

    def __init__(self, message: str, exit_code: int = 2):
        super().__init__(message)
        self.exit_code = exit_code
