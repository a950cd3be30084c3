"""The packages are standard ament_python packages that colcon builds.

They are copied into a scratch workspace (tmp/src) and built with the colcon of .venv in a
minimal environment (PATH without a ROS installation, no AMENT_PREFIX_PATH, no sourced
setup file, a private COLCON_HOME): nothing beyond the pinned requirements.txt is needed.
The resulting install space is then sourced and used: the Python packages import from it
and ament_index finds every package.
"""
import ast
import json
import os
import pathlib
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
PKGS = ('vsj_msgs_py', 'vsj_sim_ros', 'vsj_ppc_ros', 'vsj_studies', 'vsj_bringup')
BIN = pathlib.Path(sys.executable).parent
COLCON = BIN / 'colcon'
PYVER = f'python{sys.version_info.major}.{sys.version_info.minor}'
TIMEOUT = 180   # [s] for one colcon call (a build takes ~3 s here)


def _setup_call(pkg):
    """The keyword arguments of setup(...) in <pkg>/setup.py, as literals where possible."""
    tree = ast.parse((ROOT / pkg / 'setup.py').read_text())
    consts = {}
    for node in tree.body:
        if isinstance(node, ast.Assign) and isinstance(node.value, ast.Constant):
            for target in node.targets:
                if isinstance(target, ast.Name):
                    consts[target.id] = node.value.value
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and getattr(node.func, 'id', None) == 'setup':
            kwargs = {}
            for kw in node.keywords:
                try:
                    kwargs[kw.arg] = ast.literal_eval(kw.value)
                except ValueError:
                    if isinstance(kw.value, ast.Name) and kw.value.id in consts:
                        kwargs[kw.arg] = consts[kw.value.id]
            return kwargs, consts
    raise AssertionError(f'{pkg}/setup.py has no setup(...) call')


def _console_scripts(pkg):
    kwargs, _ = _setup_call(pkg)
    scripts = kwargs.get('entry_points', {}).get('console_scripts', [])
    out = {}
    for spec in scripts:
        name, target = (s.strip() for s in spec.split('=', 1))
        out[name] = target
    return out


def _env(home):
    env = {
        'PATH': f'{BIN}:/usr/bin:/bin',
        'HOME': str(home),
        'COLCON_HOME': str(home / '.colcon'),
        'PYTHONDONTWRITEBYTECODE': '1',
        'LANG': 'C.UTF-8',
    }
    return env


def _run(cmd, cwd, env):
    try:
        return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True,
                              timeout=TIMEOUT)
    except subprocess.TimeoutExpired as exc:
        pytest.fail(f'{cmd[:2]} did not finish in {TIMEOUT} s: {exc.stdout!r} {exc.stderr!r}')


@pytest.fixture(scope='module')
def workspace(tmp_path_factory):
    if not COLCON.is_file():
        pytest.fail(f'colcon not found at {COLCON}: it is pinned in requirements.txt '
                    '(colcon-common-extensions); run `make setup`')
    ws = tmp_path_factory.mktemp('colcon_ws')
    home = ws / 'home'
    home.mkdir()
    for pkg in PKGS:
        shutil.copytree(ROOT / pkg, ws / 'src' / pkg,
                        ignore=shutil.ignore_patterns('*.egg-info', '__pycache__', 'build',
                                                      'install', 'log', '*.pyc'))
    env = _env(home)
    listing = _run([str(COLCON), '--log-base', 'log', 'list', '--base-paths', 'src',
                    '--topological-order'], ws, env)
    build = _run([str(COLCON), '--log-base', 'log', 'build', '--base-paths', 'src',
                  '--build-base', 'build', '--install-base', 'install',
                  '--executor', 'sequential', '--event-handlers', 'console_cohesion+'],
                 ws, env)
    return {'ws': ws, 'env': env, 'list': listing, 'build': build}


def _build_report(workspace):
    b = workspace['build']
    return f'rc={b.returncode}\nstdout:\n{b.stdout[-4000:]}\nstderr:\n{b.stderr[-4000:]}'


def test_colcon_identifies_the_ament_python_packages(workspace):
    res = workspace['list']
    assert res.returncode == 0, res.stderr
    rows = [line.split('\t') for line in res.stdout.strip().splitlines()]
    found = {name: kind for name, _, kind in rows}
    assert found == {pkg: '(ros.ament_python)' for pkg in PKGS}, res.stdout
    # vsj_msgs_py is a dependency (exec_depend) of both others: it is built first.
    assert rows[0][0] == 'vsj_msgs_py', res.stdout


def test_colcon_build_succeeds(workspace):
    assert workspace['build'].returncode == 0, _build_report(workspace)
    assert f'{len(PKGS)} packages finished' in workspace['build'].stdout, \
        _build_report(workspace)
    assert 'failed' not in workspace['build'].stdout.lower(), _build_report(workspace)


def _prefix(workspace, pkg):
    return workspace['ws'] / 'install' / pkg


@pytest.mark.parametrize('pkg', PKGS)
def test_install_layout(workspace, pkg):
    assert workspace['build'].returncode == 0, _build_report(workspace)
    install = workspace['ws'] / 'install'
    prefix = _prefix(workspace, pkg)       # colcon's default isolated layout
    share_xml = prefix / 'share' / pkg / 'package.xml'
    assert share_xml.is_file()
    assert share_xml.read_bytes() == (ROOT / pkg / 'package.xml').read_bytes()
    markers = [prefix / 'share/ament_index/resource_index/packages' / pkg,
               install / 'share/ament_index/resource_index/packages' / pkg]   # merged layout
    assert any(m.is_file() for m in markers), markers
    site = prefix / 'lib' / PYVER / 'site-packages'
    assert (site / pkg / '__init__.py').is_file()
    src_modules = {p.relative_to(ROOT / pkg / pkg) for p in (ROOT / pkg / pkg).rglob('*.py')}
    inst_modules = {p.relative_to(site / pkg) for p in (site / pkg).rglob('*.py')}
    assert src_modules <= inst_modules, src_modules - inst_modules
    # colcon's environment hooks for the package
    assert (prefix / 'share' / pkg / 'package.dsv').is_file()


def test_bringup_installs_the_shipped_configs(workspace):
    assert workspace['build'].returncode == 0, _build_report(workspace)
    share = _prefix(workspace, 'vsj_bringup') / 'share' / 'vsj_bringup' / 'config'
    shipped = sorted(p.name for p in (ROOT / 'config').glob('*.yaml'))
    assert shipped and sorted(p.name for p in share.glob('*.yaml')) == shipped
    for name in shipped:
        assert (share / name).read_bytes() == (ROOT / 'config' / name).read_bytes(), name


@pytest.mark.parametrize('pkg', PKGS)
def test_console_scripts_land_in_lib_pkg(workspace, pkg):
    assert workspace['build'].returncode == 0, _build_report(workspace)
    declared = _console_scripts(pkg)
    if pkg == 'vsj_sim_ros':
        assert 'vsj-sim' in declared
    lib = _prefix(workspace, pkg) / 'lib' / pkg
    present = {p.name for p in lib.iterdir()} if lib.is_dir() else set()
    assert present == set(declared), (present, declared)
    site = _prefix(workspace, pkg) / 'lib' / PYVER / 'site-packages'
    for name, target in declared.items():
        script = lib / name
        assert os.access(script, os.X_OK), script
        assert script.read_text().splitlines()[0] == f'#!{sys.executable}'
        # the entry point target is installed and defines the function
        module, func = target.split(':')
        path = site.joinpath(*module.split('.')).with_suffix('.py')
        assert path.is_file(), f'{name} -> {target}: {path} not installed'
        tree = ast.parse(path.read_text())
        assert any(isinstance(n, ast.FunctionDef) and n.name == func for n in tree.body), \
            f'{name} -> {target}: no top-level def {func} in {path.name}'


def test_sourced_install_space_is_usable(workspace):
    assert workspace['build'].returncode == 0, _build_report(workspace)
    ws = workspace['ws']
    probe = (
        'import json, importlib\n'
        'from ament_index_python.packages import get_packages_with_prefixes, '
        'get_package_share_directory\n'
        f'pkgs = {list(PKGS)!r}\n'
        'print(json.dumps({"files": {p: importlib.import_module(p).__file__ for p in pkgs},'
        ' "index": {p: get_packages_with_prefixes().get(p) for p in pkgs},'
        ' "share": {p: get_package_share_directory(p) for p in pkgs}}))\n'
    )
    (ws / 'probe.py').write_text(probe)
    res = _run(['/bin/bash', '-c', f'. install/setup.bash && "{sys.executable}" probe.py'],
               ws, workspace['env'])
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout.strip().splitlines()[-1])
    for pkg in PKGS:
        prefix = str(_prefix(workspace, pkg))
        assert out['files'][pkg].startswith(prefix + '/'), out['files'][pkg]
        assert out['index'][pkg] == prefix
        assert out['share'][pkg] == f'{prefix}/share/{pkg}'


# --- static checks of the package sources ---------------------------------------------------
@pytest.mark.parametrize('pkg', PKGS)
def test_package_xml_is_format_3_ament_python(pkg):
    root = ET.parse(ROOT / pkg / 'package.xml').getroot()
    assert root.tag == 'package' and root.get('format') == '3'
    assert root.findtext('name') == pkg
    assert root.findtext('version') == _setup_call(pkg)[0]['version']
    assert root.findtext('export/build_type') == 'ament_python'
    for tag in ('description', 'maintainer', 'license'):
        assert (root.findtext(tag) or '').strip(), tag
    assert root.find('maintainer').get('email')
    assert (ROOT / pkg / 'resource' / pkg).is_file()      # ament index marker source
    assert (ROOT / pkg / pkg / '__init__.py').is_file()
    deps = [e.text for e in root if e.tag.endswith('depend')]
    if pkg != 'vsj_msgs_py':
        assert 'vsj_msgs_py' in deps


@pytest.mark.parametrize('pkg', PKGS)
def test_setup_py_and_cfg_follow_ament_python(pkg):
    kwargs, consts = _setup_call(pkg)
    assert consts.get('package_name') == pkg
    assert kwargs['name'] == pkg
    text = (ROOT / pkg / 'setup.py').read_text()
    assert "('share/ament_index/resource_index/packages', ['resource/' + package_name])" \
        in text
    assert "('share/' + package_name, ['package.xml'])" in text
    cfg = (ROOT / pkg / 'setup.cfg').read_text()
    assert f'script_dir=$base/lib/{pkg}' in cfg
    assert f'install_scripts=$base/lib/{pkg}' in cfg
