"""The project's exceptions. Every message says what failed, where, and what was expected."""


class HmpcError(Exception):
    """Base class: the CLI prints ``error: <message>`` and exits 1."""


class ConfigError(HmpcError):
    """A scenario file or an override is missing, malformed or invalid."""


class ModelError(HmpcError):
    """A robot model (URDF, frame, limits) cannot be built as asked."""


class SolverError(HmpcError):
    """A solver is missing or cannot be set up (a failure mid-run is a fallback, not this)."""


class SimulationError(HmpcError):
    """The simulation cannot start or diverged (non-finite state)."""


class OutputError(HmpcError):
    """A results location that cannot be written (not a folder, no permission, no space)."""


class Interrupted(KeyboardInterrupt):
    """SIGTERM or SIGHUP, raised in the main thread so that the Ctrl-C clean-up runs for them too."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum
