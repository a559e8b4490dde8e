"""Packaging check: the workspace builds and runs the ROS way, with the plain commands.

In a copy of the sources and a fresh ``bash -c`` (no variable of this process leaks in):
``source .venv/setup.bash`` (the venv as the ROS 2 underlay, what
``/opt/ros/jazzy/setup.bash`` is on a full installation), then ``colcon build`` with no
option: ``colcon_defaults.yaml`` names both packages, msg_defs/ (ament_cmake,
airbrake_msgs) and the root (ament_python, airbrake_ros). Every console script of
setup.py must land in install/airbrake_ros/lib/airbrake_ros/ (where ``ros2 run`` looks),
the launch files and config in share/, the generated module of airbrake_msgs in its
prefix. Then, in another fresh shell, ``source install/setup.bash`` alone must give
``ros2 interface show``, ``ros2 pkg executables``, ``ros2 launch --show-args`` and
``ros2 run airbrake_ros plant_sim`` (the real ros2 CLI of ../shared/ros2-tools; skipped
when it is not installed).
"""
import ast
import configparser
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
VENV = Path(sys.prefix)
PY_DIR = f'python{sys.version_info.major}.{sys.version_info.minor}'
# What a checkout holds besides the packages' sources: not copied.
NOT_SOURCES = ('.venv', 'build', 'install', 'log', 'out', '.git', '__pycache__',
               '.pytest_cache', '.ruff_cache', '.import_linter_cache', '*.egg-info')
DOMAIN_ID = '141'


def declared_console_scripts():
    """Names of the console_scripts entry points in setup.py (read, not run)."""
    tree = ast.parse((REPO / 'setup.py').read_text(), filename='setup.py')
    for node in ast.walk(tree):
        if not isinstance(node, ast.Dict):
            continue
        for key, value in zip(node.keys, node.values):
            if (isinstance(key, ast.Constant) and key.value == 'console_scripts'):
                specs = ast.literal_eval(value)
                return sorted(spec.split('=', 1)[0].strip() for spec in specs)
    raise AssertionError('no console_scripts in setup.py')


def installed_console_scripts(install_base):
    """Names of console_scripts in the entry_points.txt that colcon installed."""
    found = list((install_base / 'airbrake_ros' / 'lib' / PY_DIR / 'site-packages')
                 .glob('airbrake_ros-*.egg-info/entry_points.txt'))
    assert len(found) == 1, f'entry_points.txt of airbrake_ros not found once: {found}'
    parser = configparser.ConfigParser()
    parser.read(found[0])
    return sorted(parser['console_scripts'])


def fresh_shell(script: str, cwd: Path, **kwargs) -> list[str]:
    """``bash -c script`` with nothing of this process's environment but HOME."""
    env = {'HOME': os.environ.get('HOME', '/root'), 'PATH': '/usr/bin:/bin',
           'LANG': 'C.UTF-8', 'ROS_DOMAIN_ID': DOMAIN_ID,
           'COLCON_HOME': str(cwd / '.colcon_home'),  # no user defaults
           'PYTHONDONTWRITEBYTECODE': '1'}
    return dict(args=['bash', '-c', f'set -eo pipefail\n{script}'], cwd=cwd, env=env,
                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, **kwargs)


@pytest.fixture(scope='module')
def workspace(tmp_path_factory):
    """A copy of the sources, built by ``colcon build`` as the README says."""
    if not (VENV / 'setup.bash').is_file() or not (VENV / 'bin' / 'colcon').exists():
        pytest.skip(f'{VENV}/setup.bash or colcon missing: run `make env`')
    ws = tmp_path_factory.mktemp('ws')
    shutil.copytree(REPO, ws, dirs_exist_ok=True, symlinks=True,
                    ignore=shutil.ignore_patterns(*NOT_SOURCES))
    proc = subprocess.run(**fresh_shell(
        f'source {VENV}/setup.bash\ncolcon build --event-handlers console_direct+', ws),
        timeout=900)
    assert proc.returncode == 0, f'colcon build failed:\n{proc.stdout[-8000:]}'
    return ws


def test_colcon_build_installs_executables_and_messages(workspace):
    install_base = workspace / 'install'
    # Every console script of setup.py is an executable in lib/airbrake_ros/.
    declared = declared_console_scripts()
    assert declared, 'setup.py declares no console scripts'
    assert installed_console_scripts(install_base) == declared
    lib_dir = install_base / 'airbrake_ros' / 'lib' / 'airbrake_ros'
    for name in declared:
        exe = lib_dir / name
        assert exe.is_file(), f'{exe} missing; lib dir has {sorted(os.listdir(lib_dir)) if lib_dir.exists() else "nothing"}'
        assert os.access(exe, os.X_OK), f'{exe} is not executable'
    # ... and none of them went to bin/ instead.
    assert not (install_base / 'airbrake_ros' / 'bin').exists()

    # ament index and data files of airbrake_ros.
    share = install_base / 'airbrake_ros' / 'share'
    assert (share / 'ament_index' / 'resource_index' / 'packages' / 'airbrake_ros').is_file()
    assert (share / 'airbrake_ros' / 'package.xml').is_file()
    config_src = REPO / 'config'
    for pattern in ('*.yaml', '*.csv', '*.dbc', '*.json'):
        for src in config_src.rglob(pattern):
            dest = share / 'airbrake_ros' / 'config' / src.relative_to(config_src)
            assert dest.is_file(), f'{src} not installed as {dest}'
    launch_files = sorted(p.name for p in (REPO / 'launch').glob('*.launch.py'))
    assert launch_files, 'no launch files in launch/'
    assert sorted(p.name for p in (share / 'airbrake_ros' / 'launch').glob('*.launch.py')) \
        == launch_files

    # Generated interfaces of airbrake_msgs, Python module and C extension included.
    msgs_py = (install_base / 'airbrake_msgs' / 'lib' / PY_DIR / 'site-packages'
               / 'airbrake_msgs')
    assert (msgs_py / 'msg' / '__init__.py').is_file()
    for module in ('_valve_command.py', '_controller_status.py', '_valve_state.py',
                   '_state_estimate.py'):
        assert (msgs_py / 'msg' / module).is_file(), module
    assert list(msgs_py.glob('airbrake_msgs_s__rosidl_typesupport_c*.so'))
    assert (install_base / 'airbrake_msgs' / 'share' / 'airbrake_msgs' / 'msg'
            / 'ValveCommand.msg').is_file()

    # The generated module of the colcon prefix imports and serializes in a shell that
    # sourced the workspace (PYTHONPATH and LD_LIBRARY_PATH come from setup.bash).
    probe = (
        'import airbrake_msgs.msg as m\n'
        'from rclpy.serialization import serialize_message, deserialize_message\n'
        f'assert m.__file__.startswith({str(install_base)!r}), m.__file__\n'
        's = m.ControllerStatus(weights=[0.25, 0.75], solver_iterations=-1)\n'
        'assert deserialize_message(serialize_message(s), m.ControllerStatus) == s\n'
    )
    check = subprocess.run(**fresh_shell(
        f"source install/setup.bash\npython3 - <<'PY'\n{probe}PY", workspace), timeout=120)
    assert check.returncode == 0, check.stdout

    # colcon wrote nothing into the source tree but build/, install/ and log/.
    assert not list(workspace.glob('*.egg-info'))


def test_sourced_workspace_runs_the_ros2_tools(workspace):
    if not (VENV / 'bin' / 'ros2').exists():
        pytest.skip('the ros2 CLI is not installed (make env installs it from '
                    '../shared/ros2-tools when that folder is there)')
    proc = subprocess.run(**fresh_shell(
        'source install/setup.bash\n'
        'ros2 interface show airbrake_msgs/msg/ValveCommand\n'
        'echo "--- executables"\n'
        'ros2 pkg executables airbrake_ros\n'
        'echo "--- launch"\n'
        'ros2 launch airbrake_ros sim_bench.launch.py --show-args\n', workspace),
        timeout=120)
    assert proc.returncode == 0, proc.stdout
    interface, rest = proc.stdout.split('--- executables', 1)
    executables, launch_args = rest.split('--- launch', 1)
    assert 'float64 u' in interface and 'std_msgs/Header header' in interface, interface
    assert 'builtin_interfaces/Time stamp' in interface, interface  # std_msgs resolved
    assert sorted(line.split()[1] for line in executables.split('\n') if line.strip()) \
        == declared_console_scripts()
    for argument in ('controller', 'scenario', 'params_file', 'namespace', 'domain_id'):
        assert f"'{argument}'" in launch_args, launch_args

    # ros2 run starts the node of the workspace; Ctrl-C ends it cleanly.
    node = subprocess.Popen(**fresh_shell(
        'source install/setup.bash\n'
        'exec ros2 run airbrake_ros plant_sim --ros-args -p clock_mode:=lockstep',
        workspace), start_new_session=True)
    try:
        lines, deadline = [], time.monotonic() + 60
        for line in node.stdout:
            lines.append(line)
            if 'plant_sim ready' in line or time.monotonic() > deadline:
                break
        assert any('plant_sim ready: lockstep' in line for line in lines), ''.join(lines)
        os.killpg(node.pid, signal.SIGINT)
        rest, _ = node.communicate(timeout=30)
    finally:
        if node.poll() is None:
            os.killpg(node.pid, signal.SIGKILL)
            node.wait()
    assert node.returncode in (0, -signal.SIGINT, 130), ''.join(lines) + rest
