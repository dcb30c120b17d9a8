"""JSON Schemas of the config files, generated from the pydantic models.

``scene.schema.json`` describes a scene file; ``params.schema.json`` holds, under
``$defs``, the parameter model of every stage, scene builder and observer of the
built-in plugins (key ``slot/impl``, ``builder:name``, ``observer:name``).
"""

from __future__ import annotations

import json
from pathlib import Path

from .config import SceneConfig
from .plugins import BUILTIN_DISTRIBUTION, Registry
from .safe_files import check_replace, ensure_folder, write_bytes


def scene_schema() -> dict:
    return SceneConfig.model_json_schema(mode="validation")


def params_schema(registry: Registry, builtin_only: bool = True) -> dict:
    owners = {name for name, info in registry.plugins.items()
              if not builtin_only or info.distribution == BUILTIN_DISTRIBUTION}
    defs = {}
    for (slot, name), cls in sorted(registry.stages.items()):
        if registry.stage_owner(slot, name) in owners:
            defs[f"{slot}/{name}"] = cls.Params.model_json_schema()
    for kind, table in (("builder", registry.builders), ("observer", registry.observers)):
        for name, cls in sorted(table.items()):
            if registry._owner[("scene builder" if kind == "builder" else "observer", name)] in owners:
                defs[f"{kind}:{name}"] = cls.Params.model_json_schema()
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": "glaze built-in plugin parameters",
            "$defs": defs}


def render(registry: Registry) -> dict[str, str]:
    """File name -> JSON text of every schema file."""
    return {"scene.schema.json": json.dumps(scene_schema(), indent=2, sort_keys=True) + "\n",
            "params.schema.json": json.dumps(params_schema(registry), indent=2, sort_keys=True) + "\n"}


def write(registry: Registry, out_dir: str | Path, force: bool = False) -> list[Path]:
    """Write every schema file into ``out_dir`` by glaze's file rule (``safe_files``: complete or
    absent; a file there that is not one of glaze's schemas is replaced only with ``force``)."""
    out = ensure_folder(out_dir, "schema folder")
    files = render(registry)
    for name in files:  # refuse before writing any
        check_replace(out / name, "schema", force=force)
    return [write_bytes(out / name, text.encode("utf-8"), "schema", force=force, record=False)
            for name, text in files.items()]
