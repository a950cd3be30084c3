"""Each package.xml lists every third-party import of its package (exec_depend), and nothing
a package imports is missing from its manifest; the controller never imports the plant."""
import ast
import pathlib
import sys
import xml.etree.ElementTree as ET

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
PKGS = sorted(p.parent.name for p in ROOT.glob('vsj_*/package.xml'))
# Import name -> rosdep key, where they differ (the ROS message packages keep their names).
ROSDEP = {'numpy': 'python3-numpy', 'scipy': 'python3-scipy', 'yaml': 'python3-yaml',
          'matplotlib': 'python3-matplotlib', 'tqdm': 'python3-tqdm',
          'joblib': 'python3-joblib', 'dask': 'python3-dask', 'numba': 'python3-numba',
          'foxglove': 'python3-foxglove-sdk-pip', 'rosbags': 'python3-rosbags-pip',
          'pytest': 'python3-pytest', 'mcap': 'python3-mcap-pip', 'mcap_ros2': 'python3-mcap-ros2-support-pip'}


def imports(pkg):
    """Top-level names of every module imported by the package's own modules (not tests)."""
    names = set()
    for path in (ROOT / pkg / pkg).glob('*.py'):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names.update(a.name.split('.')[0] for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split('.')[0])
    return names - set(sys.stdlib_module_names) - {pkg}


def exec_depends(pkg):
    root = ET.parse(ROOT / pkg / 'package.xml').getroot()
    return {e.text.strip() for e in root if e.tag in ('depend', 'exec_depend')}


def test_packages_found():
    assert {'vsj_msgs_py', 'vsj_sim_ros', 'vsj_ppc_ros', 'vsj_studies',
            'vsj_bringup'} <= set(PKGS)


@pytest.mark.parametrize('pkg', PKGS)
def test_manifest_lists_every_import(pkg):
    needed = {ROSDEP.get(name, name) for name in imports(pkg)}
    missing = needed - exec_depends(pkg)
    assert not missing, f'{pkg}/package.xml lacks exec_depend {sorted(missing)}'


def test_controller_and_studies_layers():
    # Model-free by construction: the controller package never imports the plant.
    assert 'vsj_sim_ros' not in imports('vsj_ppc_ros')
    # The studies are ROS-free: no rclpy and no message packages.
    assert not {n for n in imports('vsj_studies') if n == 'rclpy' or n.endswith('_msgs')}
