r"""Print the URDF robot description of the plant's model.

::

    ros2 run invpend_ros urdf [--params-file config/double.yaml] [--model single|double|triple]

The model comes from the ``/**`` section overlaid with the plant's (``/**/plant``,
``/ns/plant``, ``plant``) exactly as the plant reads them (``config.model_from_params``);
``track_limit`` and ``force_limit`` of the plant become the cart joint's limits.  Without a
file the core defaults of ``--model`` (default single) are used.  No rclpy.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

import yaml

from invpend_ros.config import ConfigError, model_from_params, plant_from_params
from invpend_ros.urdf import urdf_xml


def plant_parameters(path: str) -> dict[str, Any]:
    """``ros__parameters`` of ``/**`` overlaid with the plant's section of a ROS 2 params file.

    Local reader; the lead swaps it for ``invpend_ros/paramfile.py`` once that lands.
    """
    with open(path, encoding="utf-8") as fh:
        data = yaml.safe_load(fh) or {}
    if not isinstance(data, dict):
        raise ConfigError(f"--params-file: {path} is not a mapping of node sections")
    sections: dict[str, dict[str, Any]] = {}
    for key, body in data.items():
        node = str(key).rstrip("/").rsplit("/", 1)[-1]
        params = body.get("ros__parameters") if isinstance(body, dict) else None
        sections.setdefault(node, {}).update(params or {})
    return {**sections.get("**", {}), **sections.get("plant", {})}


def build_parser() -> argparse.ArgumentParser:
    """Command-line options."""
    parser = argparse.ArgumentParser(prog="urdf", description=__doc__.split("\n\n")[0])
    parser.add_argument("--params-file", help="ROS 2 parameters YAML (config/*.yaml)")
    parser.add_argument("--model", choices=("single", "double", "triple"),
                        help="model (overrides the file's)")
    parser.add_argument("--name", default="invpend", help="robot name (default invpend)")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Print the URDF on stdout; a bad file or parameter → one line on stderr, exit 2."""
    args = build_parser().parse_args(argv)
    try:
        params = plant_parameters(args.params_file) if args.params_file else {}
        if args.model:
            params["model"] = args.model
        model = model_from_params(params)
        plant = plant_from_params(model, params)
    except (OSError, ValueError, yaml.YAMLError) as exc:
        print(f"urdf: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    sys.stdout.write(urdf_xml(model, plant.track_limit, plant.force_limit, args.name))
    return 0


if __name__ == "__main__":
    sys.exit(main())
