"""Every component schema, registered before a config is composed.

The components (people, intent estimators, agents, loggers, trial sources, robots and sensors)
declare their schemas beside their classes with ``@comanip.config.schema(group, name)``; a
schema enters Hydra's ConfigStore when its module is imported. :func:`load` imports them all:
every module of the model packages (so a new person model is one file in ``comanip/humans/``
plus ``conf/human/NAME.yaml``) and the modules that hold the others. Commands,
:func:`comanip.compose` and the tests call it before composing.
"""

from __future__ import annotations

import importlib
import pkgutil

PACKAGES = ("comanip.humans", "comanip.intent", "comanip.agents")  # every module in them
MODULES = ("comanip.loggers", "comanip.stages.collect", "comanip.robot.drivers")


def load() -> None:
    for name in PACKAGES:
        package = importlib.import_module(name)
        for info in pkgutil.iter_modules(package.__path__, prefix=f"{name}."):
            importlib.import_module(info.name)
    for name in MODULES:
        importlib.import_module(name)
