"""The one base of errors that explain a bad input (a file, a camera, a frame, a value).

Their message names the culprit and is all a user needs: the command line prints it on one line,
never with a traceback. Anything else escaping a stage is unexpected, and shows its traceback.
"""

from __future__ import annotations


class InputError(ValueError):
    """Bad input data; the message names the file, camera, frame or value and what is wrong."""
