"""glaze core: the plugin registry, stage contract, config models, scheduler and output.

Public API for plugin authors and notebooks::

    from glaze_core import hookimpl, Stage, StageParams, FieldSpec, SceneBuilder, SceneFacts, Observer
    from glaze_core import SceneBuilderAPI, simulate, load_config
"""

from .interrupts import quiet_start_if_command

quiet_start_if_command()  # first: Ctrl-C during the imports below ends `glaze` with 130 and one line

from .devices import quiet_warp  # noqa: E402

quiet_warp()

from .builder import SceneBuilderAPI  # noqa: E402
from .config import SceneConfig, load_config  # noqa: E402
from .errors import ConfigError, GlazeError, PluginError, SimulationError  # noqa: E402
from .facts import SceneFacts  # noqa: E402
from .fields import FieldSpec  # noqa: E402
from .grid import Grid  # noqa: E402
from .hookspecs import hookimpl, hookspec  # noqa: E402
from .materials import Material, Materials  # noqa: E402
from .model import StageParams, StrictModel  # noqa: E402
from .observers import Observer  # noqa: E402
from .runner import simulate  # noqa: E402
from .scene import SceneBuilder  # noqa: E402
from .stage import Stage, StageContext  # noqa: E402
from .state import State  # noqa: E402

__all__ = [
    "ConfigError", "FieldSpec", "GlazeError", "Grid", "Material", "Materials", "Observer", "PluginError",
    "SceneBuilder", "SceneBuilderAPI", "SceneConfig", "SceneFacts", "SimulationError", "Stage", "StageContext",
    "StageParams", "State", "StrictModel", "hookimpl", "hookspec", "load_config", "simulate",
]
