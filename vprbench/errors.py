"""User-facing errors.

Every error a user can cause (bad dataset folder, unknown method, broken plugin, NaN descriptors)
is raised as a :class:`VprbenchError` subclass whose message names the thing and the fix. The CLI
prints such messages in one line and exits with status 2, never with a traceback.
"""


class VprbenchError(Exception):
    """An error caused by input or environment, with a message meant for the user."""


class DatasetError(VprbenchError):
    """A dataset cannot be found, read, or is inconsistent (unequal traversals, bad ground truth)."""


class MethodError(VprbenchError):
    """A method name is unknown, a plugin fails to load, or a method returns invalid descriptors."""


class MethodUnavailable(MethodError):
    """A method exists but cannot run here (e.g. missing pretrained weights).

    ``vprbench run --methods all`` reports such a method as *skipped* with this message as the
    reason, instead of silently replacing it.
    """


class ConfigError(VprbenchError):
    """A run configuration (TOML file or ``--set`` override) is invalid."""


class RunFolderError(VprbenchError):
    """A run folder is missing, incomplete or does not follow ``docs/results-format.md``."""
