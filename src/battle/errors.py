"""The one exception type the CLI turns into a one-line message and a non-zero exit."""


class BattleError(Exception):
    """A user-facing error: bad input, a missing file, an invalid setting.

    The message must say what is wrong and, where it helps, what is valid.
    """
