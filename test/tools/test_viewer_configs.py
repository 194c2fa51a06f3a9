"""RViz config and Foxglove layout: well-formed, installed, naming topics and fields that exist.

Neither viewer runs here: these checks parse the files and compare what they name with the
package's interface (docs/interface.md), the URDF's frames and the live view's schemas.
"""

import json
from pathlib import Path
import re
import xml.etree.ElementTree as ET

import pytest
import yaml

from invpend_ros.physics.model import default_model
from invpend_ros.nodes.viewers.foxglove_layout import layout
from invpend_ros.nodes.viewers.foxglove_view import SCHEMAS, TOPICS
from invpend_ros.physics.description import urdf_xml

ROOT = Path(__file__).resolve().parents[2]
RVIZ = ROOT / 'viewers' / 'invpend.rviz'
LAYOUT = ROOT / 'viewers' / 'invpend_layout.json'
#: Issue 12's plant topics, until the plant publishes them and docs/interface.md lists them.
PLANNED = {'robot_description': 'std_msgs/String',
           'visualization': 'visualization_msgs/MarkerArray'}


def _interface_topics():
    """Topic → type from the topics table of docs/interface.md."""
    text = (ROOT / 'docs' / 'interface.md').read_text()
    rows = re.findall(r'^\| `/?([a-z_]+)` \| `([a-z_]+/[A-Za-z]+)` \|', text, re.M)
    assert rows, 'no topics table in docs/interface.md'
    return dict(rows)


def _displays():
    config = yaml.safe_load(RVIZ.read_text())
    return config, {d['Class'].split('/')[-1]: d for d in config['Visualization Manager']
                    ['Displays']}


def test_rviz_config_parses_and_names_package_topics():
    """Displays RobotModel on robot_description (reliable, transient local), TF, MarkerArray."""
    config, displays = _displays()
    assert {'RobotModel', 'TF', 'MarkerArray'} <= set(displays)
    known = {**_interface_topics(), **PLANNED}
    description = displays['RobotModel']['Description Topic']
    assert description['Value'] == '/robot_description'
    assert (description['Reliability Policy'], description['Durability Policy']) == \
        ('Reliable', 'Transient Local')
    markers = displays['MarkerArray']['Topic']
    assert markers['Value'] == '/visualization'
    assert markers['Reliability Policy'] == 'Best Effort'
    for topic in (description['Value'], markers['Value']):
        assert topic.lstrip('/') in known, topic
    assert known['visualization'] == 'visualization_msgs/MarkerArray'


def test_rviz_fixed_frame_is_the_urdf_root():
    """The fixed frame is a link of the generated URDF (its root ``world``)."""
    config, _ = _displays()
    links = {e.get('name') for e in ET.fromstring(urdf_xml(default_model(2))).iter('link')}
    assert config['Visualization Manager']['Global Options']['Fixed Frame'] in links


def _panels(node):
    """Every panel of a layout's content tree."""
    if node.get('type') == 'panel':
        yield node
    for item in node.get('items', []):
        yield from _panels(item['content'])


def _field_exists(path):
    """``/topic.a.b[1]`` names a topic of the live view and a field of its JSON schema."""
    topic, _, fields = path.partition('.')
    if topic not in SCHEMAS:
        return False
    props = SCHEMAS[topic]
    for name in re.sub(r'\[\d+\]', '', fields).split('.') if fields else []:
        props = props.get('properties', {}).get(name) or props.get('items', {}) \
            .get('properties', {}).get(name)
        if props is None:
            return False
    return True


def test_foxglove_layout_parses_and_matches_the_generator():
    """The shipped JSON is what foxglove_layout.layout() builds (regenerate it if not)."""
    shipped = json.loads(LAYOUT.read_text())
    assert shipped == json.loads(layout().to_json())
    assert shipped['version'] == 1


def test_foxglove_layout_names_live_view_topics_and_fields():
    """Every plotted path and shown topic is advertised by FoxgloveView, with that field."""
    panels = list(_panels(json.loads(LAYOUT.read_text())['content']))
    kinds = {p['panelType'] for p in panels}
    assert {'ThreeDee', 'Plot', 'RawMessages'} <= kinds
    paths = [s['value'] for p in panels if p['panelType'] == 'Plot'
             for s in p['config']['paths']]
    paths += [p['config']['topicPath'] for p in panels if p['panelType'] == 'RawMessages']
    assert paths and all(_field_exists(path) for path in paths), paths
    scene = next(p for p in panels if p['panelType'] == 'ThreeDee')
    assert set(scene['config']['topics']) <= set(TOPICS)
    assert scene['config']['followTf'] == 'world'


@pytest.mark.parametrize('path', ['/true_state.positon[1]', '/nope.x', '/force.wrench.torque'])
def test_field_check_rejects_unknown_paths(path):
    """The field check above can fail: misspelt fields and unknown topics are refused."""
    assert not _field_exists(path)


def test_viewer_files_installed():
    """setup.py installs both files under share/invpend_ros/{rviz,foxglove}."""
    ament_index_python = pytest.importorskip('ament_index_python')
    share = Path(ament_index_python.get_package_share_directory('invpend_ros'))
    assert (share / 'rviz' / 'invpend.rviz').read_text() == RVIZ.read_text()
    assert (share / 'foxglove' / 'invpend_layout.json').read_text() == LAYOUT.read_text()
