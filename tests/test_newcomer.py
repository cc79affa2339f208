"""What a new user meets first: set-up checks, output in a log, the dependency floors, --help.

- tools/check_system.sh as a non-root user on a machine without the packages prints the exact
  apt-get command and exits 1, installing nothing (emulated: PATH without the tools, `id` -u 1000);
- progress is plain lines when stderr is not a terminal (no carriage return);
- without torch, report/verify work and the commands needing torch say how to install it;
- an onnxruntime older than the floor in pyproject.toml is refused with a one-line error;
- fixed-choice options list their choices in --help.
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from cli_runner import run_cli
from d2d_deploy import progress

REPO = Path(__file__).resolve().parent.parent
CHECK = REPO / "tools" / "check_system.sh"


def fake_user_bin(tmp_path: Path) -> Path:
    """A PATH with only what the check script itself runs, and an `id` that says uid 1000."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir(parents=True)
    for tool in ("sed", "dirname"):
        (bin_dir / tool).symlink_to(subprocess.run(["sh", "-c", f"command -v {tool}"], capture_output=True,
                                                   text=True, check=True).stdout.strip())
    (bin_dir / "id").write_text("#!/bin/sh\necho 1000\n")
    (bin_dir / "id").chmod(0o755)
    return bin_dir


def run_check(tmp_path, *groups: str, **env) -> subprocess.CompletedProcess:
    full_env = {"PATH": str(fake_user_bin(tmp_path)), "PYTHON": sys.executable, **env}
    return subprocess.run(["/bin/sh", str(CHECK), *groups], capture_output=True, text=True, env=full_env)


@pytest.mark.parametrize("what, packages", [
    ("host", "gcc make"),
    ("rv32", "gcc-riscv64-unknown-elf qemu-system-misc"),  # picolibc is probed by its directory, present here
])
def test_check_system_as_user_prints_the_apt_command_and_stops(tmp_path, what, packages):
    result = run_check(tmp_path, what)
    assert result.returncode == 1, result.stderr
    assert result.stdout == ""  # nothing was installed or attempted
    assert f"sudo apt-get update && sudo apt-get install -y --no-install-recommends {packages}\n" in result.stderr


def test_check_system_as_root_installs_with_apt_without_recommends(tmp_path):
    """As root the script runs apt-get itself (a stub here that logs its arguments and installs
    nothing, so the re-probe still fails and says so)."""
    bin_dir = fake_user_bin(tmp_path)
    (bin_dir / "id").write_text("#!/bin/sh\necho 0\n")
    log = tmp_path / "apt.log"
    (bin_dir / "apt-get").write_text(f"#!/bin/sh\necho \"$*\" >> {log}\n")
    (bin_dir / "apt-get").chmod(0o755)
    result = subprocess.run(["/bin/sh", str(CHECK), "host"], capture_output=True, text=True,
                            env={"PATH": str(bin_dir), "PYTHON": sys.executable})
    assert log.read_text().splitlines() == ["update -qq", "install -y -qq --no-install-recommends gcc make"]
    assert result.stdout == "installing system packages: gcc make\n"
    assert result.returncode == 1 and "but still missing: gcc make" in result.stderr


def test_check_system_reports_every_group_at_once(tmp_path):
    result = run_check(tmp_path, "python", "host", "rv32")
    assert result.returncode == 1 and "(for: python host rv32)" in result.stderr
    assert ("--no-install-recommends gcc make gcc-riscv64-unknown-elf qemu-system-misc\n") in result.stderr


def test_check_system_python_without_ensurepip_names_python3_venv(tmp_path):
    blocker = tmp_path / "no_ensurepip" / "ensurepip"
    blocker.mkdir(parents=True)
    (blocker / "__init__.py").write_text("raise ImportError('ensurepip is not installed (emulated)')\n")
    result = run_check(tmp_path, "python", PYTHONPATH=str(blocker.parent))
    assert result.returncode == 1
    assert "--no-install-recommends python3-venv\n" in result.stderr
    assert run_check(tmp_path / "ok", "python").returncode == 0  # the real interpreter passes


def test_progress_in_a_log_is_plain_lines(capsys, monkeypatch):
    monkeypatch.setattr(progress, "LOG_INTERVAL_S", 0.0)  # a line at every update
    with progress.progress_bar(total=3, desc="job", unit="frame") as bar:
        for _ in range(3):
            bar.update(1)
    assert list(progress.progress_bar(range(2), desc="loop", unit="chunk")) == [0, 1]
    err = capsys.readouterr().err
    assert "\r" not in err
    lines = err.splitlines()
    assert [line.split(",")[0] for line in lines] == ["job: 1/3 frame", "job: 2/3 frame", "job: 3/3 frame",
                                                      "loop: 1/2 chunk", "loop: 2/2 chunk"]
    with progress.progress_bar(total=3, desc="quiet", enabled=False) as bar:
        bar.update(3)
    assert capsys.readouterr().err == ""


NO_TORCH = "import sys; sys.modules['torch'] = None; sys.argv[0] = 'd2d-deploy'; from d2d_deploy.cli import main; main()"


def d2d_without_torch(*args, cwd=None) -> subprocess.CompletedProcess:
    """The CLI in a fresh interpreter where `import torch` fails as if torch were not installed."""
    return subprocess.run([sys.executable, "-c", NO_TORCH, *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, env={**os.environ, "PYTHONPATH": str(REPO)})


def test_without_torch_help_lists_every_command_and_torch_commands_say_how_to_install():
    listing = d2d_without_torch("--help")
    assert listing.returncode == 0, listing.stderr
    for command in ("info", "train", "evaluate", "quantize", "report", "codegen", "verify"):
        assert f"  {command} " in listing.stdout
    for args in (("train", "--arch", "fcnn"), ("info",), ("quantize", "--calib", "random", "--out", "x.onnx",
                                                          "--model", "d2d_drone.models.fcnn:FCNN")):
        result = d2d_without_torch(*args)
        assert result.returncode == 2, result.stderr
        assert result.stderr.startswith(f"error: `d2d-deploy {args[0]}` needs torch") and "Traceback" not in result.stderr
        assert "pip install 'd2d-deploy[torch]'" in result.stderr and len(result.stderr.splitlines()) == 1


@pytest.fixture(scope="module")
def random_fcnn_onnx(tmp_path_factory):
    path = tmp_path_factory.mktemp("fcnn") / "fcnn.q.onnx"
    subprocess.run([sys.executable, "-m", "d2d_deploy", "quantize", "--model", "d2d_drone.models.fcnn:FCNN",
                    "--calib", "random", "--calib-frames", "4", "--quiet", "--out", str(path)], check=True,
                   capture_output=True)
    return path


def test_without_torch_report_and_verify_run(random_fcnn_onnx, tmp_path):
    report = d2d_without_torch("report", random_fcnn_onnx, "--json", tmp_path / "r.json")
    assert report.returncode == 0, report.stderr
    verify = d2d_without_torch("verify", random_fcnn_onnx, "--backend", "onnx", "--inputs", 1)
    assert verify.returncode == 0, verify.stderr
    assert "OK: 7 layers" in verify.stdout


def test_onnxruntime_below_the_floor_is_refused(random_fcnn_onnx, monkeypatch, capsys):
    import onnxruntime

    from d2d_deploy.deps import floor_of

    floor = floor_of("onnxruntime")
    pyproject = (REPO / "pyproject.toml").read_text()
    assert f'"onnxruntime>={floor}"' in pyproject  # the installed metadata is this tree's
    major, minor = map(int, floor.split(".")[:2])
    monkeypatch.setattr(onnxruntime, "__version__", f"{major}.{minor - 1}.2")
    code, _, err = run_cli(monkeypatch, capsys, "verify", random_fcnn_onnx, "--backend", "onnx", "--inputs", 1)
    assert code == 2
    assert err == (f"error: onnxruntime {major}.{minor - 1}.2 is installed; the onnx backend needs >= {floor} "
                   f"(older ones have no CPU ConvInteger for uint8 x int8): pip install 'onnxruntime>={floor}'\n")
    monkeypatch.setattr(onnxruntime, "__version__", f"{floor}.dev20260101")  # a build of the floor release passes
    code, out, err = run_cli(monkeypatch, capsys, "verify", random_fcnn_onnx, "--backend", "onnx", "--inputs", 1)
    assert code == 0, err


def test_fixed_choice_options_list_their_choices(monkeypatch, capsys):
    from d2d_deploy.verify import available_backends

    code, out, _ = run_cli(monkeypatch, capsys, "verify", "--help")
    assert code == 0
    assert f"--backend [{'|'.join(sorted(available_backends()))}]" in out
    code, _, err = run_cli(monkeypatch, capsys, "verify", "m.onnx", "--backend", "nosuch")
    assert code == 2 and "'nosuch' is not one of" in err
