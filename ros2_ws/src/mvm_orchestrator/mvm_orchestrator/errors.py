"""The orchestrator's exceptions, shared by the node and its procedures."""


class OrchestratorError(Exception):
    """A request that cannot be carried out; the message says why."""


class Stopped(Exception):
    """The running goal was cancelled or preempted."""
