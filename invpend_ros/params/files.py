r"""
ROS 2 parameter files read the way a node started with ``--params-file`` gets them.  No rclpy.

A file maps node keys to ``{ros__parameters: {...}}``; a mapping nested inside
``ros__parameters`` is a group of parameters named ``group.name``.  The rules below are those of
ROS 2 Jazzy (rcl's YAML parser and rclpy), checked against rclpy by starting a node in several
namespaces with every kind of key:

* **Keys are fully qualified node names.**  A key without a leading ``/`` gets one:
  ``controller`` is ``/controller``, the node ``controller`` of the root namespace only, and
  ``ns/controller`` is ``/ns/controller``.
* **Wildcards are whole name segments.**  ``**`` matches any number of segments, none
  included: ``/**`` is every node, ``/**/controller`` a node named ``controller`` in any
  namespace (the root one too).  ``*`` matches exactly one segment: ``/*`` is every node of the
  root namespace, ``/ns/*`` every node directly in ``/ns``.
* **Later beats earlier, not specific beats general.**  Every section whose key matches the
  node applies, in order of the first appearance of its key (over the files, in the order they
  are given); a later section overrides the parameters of an earlier one.  A key that appears
  again in a later file updates its section where the key first appeared.  With the usual
  layout — ``/**`` first, node sections after it, an override file last — the node's own
  section therefore beats the wildcard.

Config names: :func:`config_file` resolves ``single``, ``single.yaml`` or a path to a file.
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import yaml

PACKAGE = "invpend_ros"


class ParamFileError(ValueError):
    """A parameter file cannot be read; the message is one line naming the file."""


def load(path: str | os.PathLike) -> dict:
    """
    Read a parameter file as a mapping of node keys (see the module docstring).

    Parameters
    ----------
    path : str or path-like
        The YAML file.

    Returns
    -------
    dict
        Its top-level mapping (empty for an empty file).

    Raises
    ------
    ParamFileError
        The file cannot be read, is not YAML or is not a mapping (one line naming it).
    """
    try:
        doc = yaml.safe_load(Path(path).read_text()) or {}
    except OSError as exc:
        raise ParamFileError(f"params file {path}: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        raise ParamFileError(f"params file {path}: invalid YAML ({exc})") from None
    if not isinstance(doc, dict):
        raise ParamFileError(f"params file {path}: not a mapping of node names")
    return doc


def node_fqn(node: str, namespace: str = "") -> str:
    """
    Return the fully qualified name of ``node`` in ``namespace``.

    Parameters
    ----------
    node : str
        The node's name.
    namespace : str
        Its namespace; ``""`` or ``"/"`` is the root namespace.

    Returns
    -------
    str
        ``/ns/node``, or ``/node`` in the root namespace.
    """
    ns = namespace.strip("/")
    return f"/{ns}/{node}" if ns else f"/{node}"


def key_pattern(key: str) -> re.Pattern:
    """
    Regular expression of the fully qualified node names a section key matches.

    Parameters
    ----------
    key : str
        A section key: a node name, a path, ``*`` (one segment) or ``**`` (any number).

    Returns
    -------
    re.Pattern
        A pattern to ``fullmatch`` against a name from :func:`node_fqn`.
    """
    regex = ""
    for part in str(key).strip("/").split("/"):
        if part == "**":
            regex += "(?:/[^/]+)*"
        elif part == "*":
            regex += "/[^/]+"
        else:
            regex += "/" + re.escape(part)
    return re.compile(regex)


def flatten(params: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """
    Nested parameter groups as dotted names: ``{a: {b: 1}}`` → ``{"a.b": 1}``.

    Parameters
    ----------
    params : mapping
        A ``ros__parameters`` mapping, groups nested.
    prefix : str
        Prepended to every name (the enclosing groups, with their dots).

    Returns
    -------
    dict
        One entry per parameter, named ``group.name``.
    """
    out: dict[str, Any] = {}
    for name, value in params.items():
        if isinstance(value, dict):
            out.update(flatten(value, f"{prefix}{name}."))
        else:
            out[f"{prefix}{name}"] = value
    return out


def sections(docs: Mapping[str, Any] | Sequence[Mapping[str, Any]]) -> dict[str, dict]:
    """
    Merge files into ``{"/key": parameters}`` in first-appearance order (module docstring).

    Parameters
    ----------
    docs : mapping or sequence of mappings
        Parameter files as :func:`load` returns them, in command-line order.

    Returns
    -------
    dict
        Flattened parameters per section key (with a leading ``/``); a key repeated in a
        later file updates its first section.
    """
    out: dict[str, dict] = {}
    for doc in [docs] if isinstance(docs, Mapping) else docs:
        for key, body in doc.items():
            params = body.get("ros__parameters") if isinstance(body, dict) else None
            if isinstance(params, dict):
                out.setdefault("/" + str(key).strip("/"), {}).update(flatten(params))
    return out


def node_params(docs: Mapping[str, Any] | Sequence[Mapping[str, Any]], node: str,
                namespace: str = "") -> dict[str, Any]:
    """
    Return the parameters the node ``namespace/node`` gets from one file or several in order.

    Parameters
    ----------
    docs : mapping or sequence of mappings
        Parameter files as :func:`load` returns them, in command-line order.
    node, namespace : str
        The node's name and namespace (``""`` or ``"/"``: the root namespace).

    Returns
    -------
    dict
        Every matching section applied in order, later values winning (module docstring).
    """
    name = node_fqn(node, namespace)
    out: dict[str, Any] = {}
    for key, params in sections(docs).items():
        if key_pattern(key).fullmatch(name):
            out.update(params)
    return out


def loop_params(path: str | os.PathLike, time_mode: str | None = None) -> dict[str, dict]:
    """Return what the plant, the estimator and the controller get from one params file.

    Parameters
    ----------
    path : str or os.PathLike
        A ROS 2 params file (``config/*.yaml``).
    time_mode : str or None, optional
        Overrides ``time_mode`` for all three (None: the file's).

    Returns
    -------
    dict[str, dict]
        ``{"plant": …, "estimator": …, "controller": …}``, each the node's values in the root
        namespace (:func:`node_params`; names the file does not set are absent).

    Raises
    ------
    ParamFileError
        When the file cannot be read or parsed.
    """
    docs = load(path)
    out = {n: node_params(docs, n) for n in ("plant", "estimator", "controller")}
    if time_mode is not None:
        for values in out.values():
            values["time_mode"] = time_mode
    return out


def source_config_dir() -> Path:
    """
    Return the ``config/`` directory next to this package.

    Returns
    -------
    pathlib.Path
        The source checkout's ``config/`` (it may not exist in an installed package).
    """
    return Path(__file__).resolve().parents[2] / "config"


def installed_config_dir() -> Path | None:
    """
    Return the installed ``share/invpend_ros/config``.

    Returns
    -------
    pathlib.Path or None
        The directory, or ``None`` when the package is not installed (or ament is absent).
    """
    try:
        from ament_index_python.packages import get_package_share_directory
        return Path(get_package_share_directory(PACKAGE), "config")
    except (ImportError, LookupError, OSError, ValueError):
        return None


def config_file(name: str | os.PathLike) -> Path:
    """
    Resolve a config name to a file.

    Parameters
    ----------
    name : str or path-like
        A path to an existing ``.yaml`` / ``.yml`` file, or a config name with or without the
        suffix (``single``, ``single.yaml``).

    Returns
    -------
    pathlib.Path
        The file itself; else ``<name>.yaml`` in the source checkout's ``config/`` (the config
        of the code that runs), else in the installed share directory; when neither has it,
        the source checkout's path (whose absence the caller reports).
    """
    path = Path(name)
    if path.suffix in (".yaml", ".yml") and path.is_file():
        return path
    file = path.name if path.suffix in (".yaml", ".yml") else f"{path.name}.yaml"
    dirs: Iterable[Path | None] = (source_config_dir(), installed_config_dir())
    for d in dirs:
        if d is not None and (d / file).is_file():
            return d / file
    return source_config_dir() / file
