"""The one exception type of fault_monitor.bag: every message names the file and the problem."""


class BagError(Exception):
    pass
