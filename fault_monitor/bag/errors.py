"""The one exception type of fault_monitor.bag: every message names the file and the problem, on one line."""


class BagError(Exception):
    pass


def one_line(text: object, limit: int = 200) -> str:
    """Return an exception's text as one line of at most `limit` characters (for messages that quote library errors)."""
    flat = " ".join(str(text).split())
    return flat if len(flat) <= limit else flat[:limit - 3] + "..."
