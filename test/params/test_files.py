"""Parameter files: ROS 2's key matching and precedence, and config-name resolution.

The expected values are written out by hand from the rules of ROS 2 Jazzy; the last test asks
rclpy itself (a node started with the same files in several namespaces) and compares.
"""

import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from invpend_ros.params import files as pf

ROOT = Path(__file__).resolve().parents[2]

KEYS = """
/**:
  ros__parameters: {a: all, z: all}
/**/n:
  ros__parameters: {b: any_ns_n}
n:
  ros__parameters: {c: bare}
/ns/n:
  ros__parameters: {d: exact, a: exact}
/*:
  ros__parameters: {e: one_segment, z: one_segment}
/ns/*:
  ros__parameters: {f: ns_star}
/**/ns/n:
  ros__parameters: {g: any_then_ns}
/other/n:
  ros__parameters: {h: other}
"""

EXPECTED = {
    "": {"a": "all", "z": "one_segment", "b": "any_ns_n", "c": "bare", "e": "one_segment"},
    "/ns": {"a": "exact", "z": "all", "b": "any_ns_n", "d": "exact", "f": "ns_star",
            "g": "any_then_ns"},
    "/x/ns": {"a": "all", "z": "all", "b": "any_ns_n", "g": "any_then_ns"},
}


@pytest.mark.parametrize("namespace", sorted(EXPECTED))
def test_wildcards_and_exact_keys(namespace):
    """``/**`` any depth, ``*`` one segment, a bare key is the root namespace's node."""
    assert pf.node_params(yaml.safe_load(KEYS), "n", namespace) == EXPECTED[namespace]


def test_node_section_after_wildcard_wins_and_order_decides():
    """The usual layout lets the node's section win; a wildcard written after it wins instead."""
    usual = {"/**": {"ros__parameters": {"a": 1, "b": 1}},
             "/**/n": {"ros__parameters": {"a": 2}}}
    assert pf.node_params(usual, "n") == {"a": 2, "b": 1}
    reversed_ = {"/ns/n": {"ros__parameters": {"a": 2}},
                 "/**": {"ros__parameters": {"a": 1}}}
    assert pf.node_params(reversed_, "n", "ns") == {"a": 1}


def test_several_files_update_a_key_where_it_first_appeared():
    """A key repeated in a later file keeps its first position (rcl merges the files so)."""
    first = {"/**": {"ros__parameters": {"a": 1}}, "/ns/n": {"ros__parameters": {"a": 2}}}
    second = {"/**": {"ros__parameters": {"a": 3}}}
    assert pf.node_params([first, second], "n", "/ns") == {"a": 2}
    override = {"/ns/n": {"ros__parameters": {"a": 4, "b": 5}}}
    assert pf.node_params([first, override], "n", "ns") == {"a": 4, "b": 5}


def test_nested_groups_and_ignored_sections():
    """Nested mappings are dotted names; a section without ros__parameters gives nothing."""
    doc = {"/**": {"ros__parameters": {"g": {"x": 1, "y": {"z": 2}}, "w": [1.0]}},
           "/**/n": {"other": {"a": 1}}, "/n": None}
    assert pf.node_params(doc, "n") == {"g.x": 1, "g.y.z": 2, "w": [1.0]}
    assert pf.node_fqn("n", "/a/b/") == "/a/b/n" and pf.node_fqn("n", "/") == "/n"


def test_load_errors_are_one_line(tmp_path):
    """A missing file, bad YAML and a non-mapping each give a ParamFileError naming the file."""
    bad = tmp_path / "bad.yaml"
    for text, reason in (("a: [1,", "invalid YAML"), ("[1, 2]", "not a mapping")):
        bad.write_text(text)
        with pytest.raises(pf.ParamFileError, match=rf"^params file {bad}: {reason}"):
            pf.load(bad)
    with pytest.raises(pf.ParamFileError, match=r"No such file"):
        pf.load(tmp_path / "none.yaml")
    (tmp_path / "empty.yaml").write_text("")
    assert pf.load(tmp_path / "empty.yaml") == {}


def test_config_file_resolution(tmp_path):
    """A path is itself; a name with or without .yaml is the source checkout's config."""
    own = tmp_path / "mine.yaml"
    own.write_text("{}")
    assert pf.config_file(own) == own
    assert pf.config_file("single") == ROOT / "config" / "single.yaml"
    assert pf.config_file("double.yaml") == ROOT / "config" / "double.yaml"
    assert pf.config_file("nothing") == ROOT / "config" / "nothing.yaml"
    assert pf.config_file(ROOT / "config" / "triple.yaml") == ROOT / "config" / "triple.yaml"


RCLPY_PROBE = """
import json, sys
import rclpy
from rclpy.context import Context
from rclpy.node import Node
files, namespaces = sys.argv[1:-1], sys.argv[-1].split(",")
args = ["--ros-args"] + [a for f in files for a in ("--params-file", f)]
out = {}
for ns in namespaces:
    ctx = Context()
    rclpy.init(args=args, context=ctx)
    node = Node("n", namespace=ns, context=ctx,
                automatically_declare_parameters_from_overrides=True)
    out[ns] = {name: p.value for name, p in node.get_parameters_by_prefix("").items()
               if name not in ("use_sim_time", "start_type_description_service")}
    node.destroy_node()
    rclpy.shutdown(context=ctx)
print(json.dumps(out))
"""


@pytest.mark.ros
def test_matches_rclpy(tmp_path):
    """A node rclpy starts in each namespace gets what node_params says (two files)."""
    first = tmp_path / "first.yaml"
    first.write_text(KEYS)
    second = tmp_path / "second.yaml"
    second.write_text("/**:\n  ros__parameters: {a: again, y: second}\n"
                      "/x/ns/n:\n  ros__parameters: {z: last}\n")
    namespaces = ["/", "/ns", "/x/ns", "/other"]
    proc = subprocess.run([sys.executable, "-c", RCLPY_PROBE, str(first), str(second),
                           ",".join(namespaces)], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr[-2000:]
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    docs = [pf.load(first), pf.load(second)]
    for ns in namespaces:
        assert got[ns] == pf.node_params(docs, "n", ns), ns
