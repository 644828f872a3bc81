"""The examples run as a user runs them: the script in a fresh interpreter, the notebook in a real Jupyter
kernel (nbclient), and what they print is the study's own numbers."""

import json
import re
import runpy
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from study import path, validate
from study.paths import DEFAULT_ROBOT, ROOT

EXAMPLES = ROOT / "examples"
#: The script prints errors with 4 significant digits (%.3e): equal to the API's numbers to half a unit of
#: the last digit, 5e-4 relative.
PRINTED_RTOL = 5e-4
#: A cell of the notebook runs in well under a second here; a cell still running after this long has hung.
CELL_TIMEOUT_S = 120


def _user_robot(tmp_path) -> Path:
    """A user's own robot: the D3S-800 with 10 % longer arms and forearms, in a folder of its own."""
    text = DEFAULT_ROBOT.read_text()
    for key in ("L", "Lf"):
        match = re.search(rf"^{key}\s*=\s*\{{\s*value\s*=\s*([0-9.eE+-]+)", text, flags=re.M)
        assert match, f"models/d3s800.toml has no line '{key} = ...'"
        text = text[:match.start(1)] + repr(1.1 * float(match.group(1))) + text[match.end(1):]
    robot = tmp_path / "my_delta.toml"
    robot.write_text(text)
    return robot


def _rows(stdout: str) -> list[list[float]]:
    """The per-chain rows of the script's table: chain, max|dtheta|, max|domega|, relative, peak."""
    return [[float(x) for x in line.split()] for line in stdout.splitlines() if re.match(r"^\s+[123]\s", line)]


def test_script_validates_a_user_robot_file(tmp_path):
    robot = _user_robot(tmp_path)
    args = [str(robot), "--plan", "30", "--elevation", "0", "--duration", "0.05"]
    out = subprocess.run([sys.executable, str(EXAMPLES / "validate_my_robot.py"), *args], cwd=tmp_path,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "status ok" in out.stdout
    rows = _rows(out.stdout)
    check = validate(robot, path(plan=30.0, elevation=0.0, duration=0.05))
    assert [r[0] for r in rows] == [1, 2, 3]
    for row, (_, m) in zip(rows, check.metrics.iterrows()):
        for printed, value in zip(row[1:], (m.max_abs_theta_error, m.max_abs_omega_error,
                                            m.rel_max_omega_error, m.peak_omega)):
            assert printed == pytest.approx(value, rel=PRINTED_RTOL)
    # longer arms than the D3S-800 change the peak rates: the script read the user's file
    default = validate(None, path(plan=30.0, elevation=0.0, duration=0.05))
    assert abs(rows[0][4] - default.metrics.peak_omega.iloc[0]) > 1e-3


def test_script_error_is_one_line_and_exit_2(tmp_path, monkeypatch, capsys):
    # The script's own main() in this process (the fresh interpreter is test_script_validates_a_user_robot_file's):
    # its return value is the exit status (``sys.exit(main())``), its stderr the one error line.
    monkeypatch.chdir(tmp_path)
    script = runpy.run_path(str(EXAMPLES / "validate_my_robot.py"), run_name="validate_my_robot")
    assert script["main"](["--variant", "flarm=sideways"]) == 2
    captured = capsys.readouterr()
    assert captured.err.count("\n") == 1 and "flarm" in captured.err and captured.out == ""


def test_notebook_runs(tmp_path, monkeypatch):
    nbformat = pytest.importorskip("nbformat", reason="the notebook test needs the docs extra: "
                                   "pip install -e '.[docs]'")
    nbclient = pytest.importorskip("nbclient", reason="the notebook test needs the docs extra: "
                                   "pip install -e '.[docs]'")
    pytest.importorskip("ipykernel", reason="the notebook test needs the docs extra: pip install -e '.[docs]'")
    # A kernel spec naming this interpreter: the one ipykernel installs says 'python', whichever is first on
    # PATH (the tests run as .venv/bin/python without an activated venv).
    spec_dir = tmp_path / "jupyter" / "kernels" / "delta-study"
    spec_dir.mkdir(parents=True)
    (spec_dir / "kernel.json").write_text(json.dumps({
        "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
        "display_name": "delta-study", "language": "python"}))
    monkeypatch.setenv("JUPYTER_PATH", str(tmp_path / "jupyter"))
    monkeypatch.setenv("MPLBACKEND", "module://matplotlib_inline.backend_inline")
    # One BLAS thread in the kernel, as in the sweep's workers: the least-squares cell (251 samples of 66 x 66
    # solves) took 3.5 s single-threaded and 83 s with default threading while other jobs shared the 2 cores.
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        monkeypatch.setenv(var, "1")
    work = tmp_path / "work"  # the notebook runs anywhere, not only from the project's folder
    work.mkdir()
    shutil.copy(EXAMPLES / "validate_my_robot.ipynb", work)
    nb = nbformat.read(work / "validate_my_robot.ipynb", as_version=4)
    nbclient.NotebookClient(nb, kernel_name="delta-study", timeout=CELL_TIMEOUT_S,
                            resources={"metadata": {"path": str(work)}}).execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    text = "\n".join(o.get("text", "") for o in outputs if o.output_type == "stream")
    assert any("image/png" in o.get("data", {}) for o in outputs)  # the figure was drawn
    # The verdict cell prints the API's own number, and the stated model is exact on the paper's path.
    match = re.search(r"largest arm-rate error of the stated model: (\S+) rad/s \(stated accuracy (\S+) rad/s\): "
                      r"(\w+)", text)
    assert match, text
    worst = validate(None, path()).max_abs_omega_error
    assert float(match.group(1)) == pytest.approx(worst, rel=PRINTED_RTOL)
    assert match.group(3) == "exact" and float(match.group(1)) < float(match.group(2))
    assert "inconsistent" in text  # the flarm=azimuth reading reports itself
