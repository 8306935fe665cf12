"""`ros2 run radar_repr_ros <exe>` compatibility: colcon build the package and resolve its
executables the way ros2run does (ament_index_python: package prefix + lib/<package>/)."""
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
colcon = shutil.which("colcon", path=str(Path(sys.executable).parent)) or shutil.which("colcon")


@pytest.mark.skipif(colcon is None, reason="colcon-core is a test dependency (requirements/test.txt)")
def test_colcon_build_installs_executables_where_ros2_run_finds_them(tmp_path):
    src = tmp_path / "src" / "radar_repr_ros"
    src.parent.mkdir(parents=True)
    ignore = shutil.ignore_patterns(".venv", ".git", "bags", "build", "install", "log", "__pycache__", "*.egg-info",
                                    "reports")
    shutil.copytree(ROOT, src, ignore=ignore)
    env = dict(os.environ)
    proc = subprocess.run([colcon, "build", "--base-paths", "src"], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]

    prefix = tmp_path / "install" / "radar_repr_ros"
    # what `ros2 run` does: find the package prefix through the ament index, then lib/<pkg>/<exe>
    code = ("import sys; from ament_index_python.packages import get_package_prefix; "
            "print(get_package_prefix('radar_repr_ros'))")
    env["AMENT_PREFIX_PATH"] = str(prefix)
    found = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=60)
    assert found.returncode == 0, found.stderr
    assert Path(found.stdout.strip().splitlines()[-1]) == prefix
    exe = prefix / "lib" / "radar_repr_ros" / "radar-repr"
    assert exe.is_file() and os.access(exe, os.X_OK)
    assert (prefix / "share" / "radar_repr_ros" / "package.xml").is_file()
    # the installed script runs (with the built package on the path, as setup.bash would arrange)
    site = next((prefix / "lib").glob("python3*/site-packages"))
    env["PYTHONPATH"] = str(site) + os.pathsep + env.get("PYTHONPATH", "")
    run = subprocess.run([sys.executable, str(exe), "--help"], env=env, capture_output=True, text=True,
                         timeout=60, cwd=tmp_path)
    assert run.returncode == 0 and "simulate" in run.stdout
