r"""Print the URDF robot description of the plant's model.

::

    ros2 run invpend_ros urdf [--params-file config/double.yaml] [--model single|double|triple]

The model comes from the sections of the file that apply to the plant of the root namespace
(``/**``, ``/**/plant``, ``plant``; :func:`invpend_ros.params.files.node_params`), read as the
plant reads them (``config.model_from_params``);
``track_limit`` and ``force_limit`` of the plant become the cart joint's limits.  Without a
file the core defaults of ``--model`` (default single) are used.  No rclpy.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from invpend_ros.params import files as paramfile
from invpend_ros.params.settings import plant_from_params
from invpend_ros.params.settings import model_from_params
from invpend_ros.physics.description import urdf_xml


def plant_parameters(path: str) -> dict[str, Any]:
    """Return the parameters the plant of the root namespace gets from the params file."""
    return paramfile.node_params(paramfile.load(path), "plant")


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
    except ValueError as exc:     # ConfigError, ParamFileError
        print(f"urdf: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    sys.stdout.write(urdf_xml(model, plant.track_limit, plant.force_limit, args.name))
    return 0


if __name__ == "__main__":
    sys.exit(main())
