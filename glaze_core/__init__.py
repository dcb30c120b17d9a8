"""glaze core: the plugin registry, stage contract, config models, scheduler and output.

Public API for plugin authors and notebooks::

    from glaze_core import hookimpl, Stage, StageParams, FieldSpec, SceneBuilder, Observer
    from glaze_core import SceneBuilderAPI, simulate, load_config
"""

from .builder import SceneBuilderAPI
from .config import SceneConfig, load_config
from .errors import ConfigError, GlazeError, PluginError, SimulationError
from .fields import FieldSpec
from .grid import Grid
from .hookspecs import hookimpl, hookspec
from .materials import Material, Materials
from .model import StageParams, StrictModel
from .observers import Observer
from .runner import simulate
from .scene import SceneBuilder
from .stage import Stage, StageContext
from .state import State

__all__ = [
    "ConfigError", "FieldSpec", "GlazeError", "Grid", "Material", "Materials", "Observer", "PluginError",
    "SceneBuilder", "SceneBuilderAPI", "SceneConfig", "SimulationError", "Stage", "StageContext",
    "StageParams", "State", "StrictModel", "hookimpl", "hookspec", "load_config", "simulate",
]
