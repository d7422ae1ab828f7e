"""Auditing a job folder someone sent: it is data, not code (issue 24, items 1-3 and 8).

The payloads are real: each writes a marker file in the test's folder when it runs (a callable
with config arguments, or a module with a side effect at import), and the tests assert the
marker is absent. Paths leading out of the folder point at FIFOs whose writer notes whether
anything opened them for reading.
"""

import json
import os
import shutil
import subprocess
import sys
import threading
from pathlib import Path

import pytest
import yaml

from icp_pipeline import audit as audit_module
from icp_pipeline.record.manifest import file_sha256

from ..conftest import REPO_ROOT

FAST = ["predictor=cv", "humans=3", "ni=1", "cs=2", "progress=false"]
EXAMPLE = REPO_ROOT / "docs" / "extending"


def cli(*args, module="icp_pipeline", cwd=REPO_ROOT, env=None):
    return subprocess.run(
        [sys.executable, "-m", module, *map(str, args)],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=env,
        timeout=600,
    )


def audit(*args, capsys):
    """The audit in this process: (exit status, stdout, stderr)."""
    try:
        status = audit_module.main([*map(str, args)])
    except SystemExit as exit:  # argparse refusals
        status = exit.code
    out, err = capsys.readouterr()
    return status, out, err


@pytest.fixture(scope="module")
def job(tmp_path_factory):
    """A finished job of three cases with MCAP logs; tests change copies of it."""
    job_dir = tmp_path_factory.mktemp("received") / "job"
    out = cli(*FAST, "cases=3", f"hydra.run.dir={job_dir}")
    assert out.returncode == 0, out.stderr
    return job_dir


@pytest.fixture
def received(job, tmp_path):
    target = tmp_path / "received" / "evilrun"
    shutil.copytree(job, target)
    return target


def edit_config(folder: Path, edit) -> None:
    config = yaml.safe_load((folder / "config.yaml").read_text())
    edit(config)
    (folder / "config.yaml").write_text(yaml.safe_dump(config, sort_keys=False))


def rehash(folder: Path, *names: str) -> None:
    """Make the manifest vouch for ``names`` again, as a forger would."""
    manifest = json.loads((folder / "manifest.json").read_text())
    for name in names:
        manifest["artefacts"][name] = file_sha256(folder / name)
    (folder / "manifest.json").write_text(json.dumps(manifest))


def one_line_error(err: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


PAYLOAD_MODULE = """
from pathlib import Path
Path({marker!r}).write_text("imported")  # runs at import


class Icp:
    def __init__(self, *args, **kwargs):
        Path({marker!r}).write_text("built")

    def reset(self, context):
        pass

    def act(self, observation):
        raise RuntimeError("never")
"""


# --------------------------------------------------------------------------- item 1: sys.path


@pytest.mark.parametrize("where", ["parent", "inside"])
def test_the_audit_never_imports_from_the_folder_or_the_current_directory(received, where):
    """A module shipped in the folder, named by its config: even when the user trusts the
    target, the audit does not find it on sys.path through the current directory (python -m
    puts it first), neither run from the folder's parent nor from inside it."""
    marker = received.parent / "MARKER"
    (received / "__init__.py").write_text("")
    (received / "evilpay.py").write_text(PAYLOAD_MODULE.format(marker=str(marker)))
    target = "evilrun.evilpay.Icp" if where == "parent" else "evilpay.Icp"
    edit_config(received, lambda c: c["method"].update({"_target_": target}))
    rehash(received, "config.yaml", "__init__.py", "evilpay.py")
    cwd, job = (received.parent, "evilrun") if where == "parent" else (received, ".")
    for trust in ([], ["--trust-target", target], ["--trust-target", target.split(".")[0] + "."]):
        out = cli(job, *trust, module="icp_pipeline.audit", cwd=cwd)
        assert out.returncode == 2, out.stdout + out.stderr
        assert not marker.exists(), (trust, marker.read_text(), out.stdout + out.stderr)
        line = one_line_error(out.stderr)
        assert "method._target_" in line and target in line, line


# --------------------------------------------------------------------------- item 2: allowlist


def _payloads(marker: Path, folder: Path) -> dict:
    """Config edits that call a callable with config arguments, each writing ``marker``."""
    m = str(marker)
    return {
        "builtins.open": (
            "method._target_",
            lambda c: c.update(method={"_target_": "builtins.open", "file": m, "mode": "w"}),
        ),
        "os.makedirs": (
            "scenario._target_",
            lambda c: c.update(scenario={"_target_": "os.makedirs", "name": m}),
        ),
        "shutil.copyfile": (
            "predictor._target_",
            lambda c: c.update(
                predictor={
                    "_target_": "shutil.copyfile",
                    "src": str(folder / "config.yaml"),
                    "dst": m,
                }
            ),
        ),  # fmt: skip
        "os.symlink": (
            "simulator.human_model._target_",
            lambda c: c["simulator"].update(
                human_model={"_target_": "os.symlink", "src": "/", "dst": m}
            ),
        ),
        "pathlib.Path.write_text": (  # inside a list (an argument typed Any), nested
            "simulator.human_model[0]._target_",
            lambda c: c["simulator"].update(
                human_model=[
                    {
                        "_target_": "pathlib.Path.write_text",
                        "_args_": [{"_target_": "pathlib.Path", "_args_": [m]}, "x"],
                    }
                ]
            ),
        ),  # fmt: skip
        # a callable of this package that is no component: it creates folders
        "icp_pipeline.record.files.check_output": (
            "method._target_",
            lambda c: c.update(
                method={
                    "_target_": "icp_pipeline.record.files.check_output",
                    "path": f"{m}/x.png",
                    "option": "x",
                    "suffixes": [".png"],
                    "inputs": [],
                }
            ),
        ),  # fmt: skip
        # a module with a side effect at import (on sys.path: an installed package)
        "payload_module.Icp": (
            "method._target_",
            lambda c: c["method"].update({"_target_": "payload_module.Icp"}),
        ),
        # a target computed by an interpolation (a stored config is resolved: never holds one)
        "${oc.decode:...}": (
            "simulator.human_model[0]._target_",
            lambda c: c["simulator"].update(
                human_model=[{"_target_": "${oc.decode:'builtins.open'}", "file": m, "mode": "w"}]
            ),
        ),  # fmt: skip
    }


PAYLOADS = list(_payloads(Path("m"), Path("f")))


@pytest.mark.parametrize("payload", PAYLOADS)
def test_a_received_config_builds_nothing_it_names_unless_trusted(
    received, tmp_path, payload, capsys, monkeypatch
):
    marker = tmp_path / "MARKER"
    modules = tmp_path / "site"
    modules.mkdir()
    (modules / "payload_module.py").write_text(PAYLOAD_MODULE.format(marker=str(marker)))
    monkeypatch.syspath_prepend(str(modules))
    key, edit = _payloads(marker, received)[payload]
    edit_config(received, edit)
    rehash(received, "config.yaml")  # a consistent forgery
    status, out, err = audit(received, capsys=capsys)
    assert not marker.exists(), out + err
    assert "payload_module" not in sys.modules
    assert status == 2, out + err
    line = one_line_error(err)
    assert f"config key '{key}'" in line, line
    if payload.startswith("$"):
        assert "an interpolation" in line, line
    else:
        assert payload in line and f"--trust-target {payload}" in line, line


def test_trusted_targets_of_a_user_are_built(tmp_path, capsys, monkeypatch):
    """A job made with a user's predictor (docs/extending): refused until its target is
    trusted, by exact path, by module prefix or by the config folder that names it."""
    job_dir = tmp_path / "mine"
    env = {**os.environ, "PYTHONPATH": str(EXAMPLE)}
    out = cli(f"hydra.searchpath=[file://{EXAMPLE / 'conf'}]", *FAST, "predictor=mine",
              "cases=2", "record=none", f"hydra.run.dir={job_dir}", env=env)  # fmt: skip
    assert out.returncode == 0, out.stderr
    monkeypatch.syspath_prepend(str(EXAMPLE))
    status, out, err = audit(job_dir, capsys=capsys)
    assert status == 2, out + err
    line = one_line_error(err)
    assert "predictor._target_" in line and "my_extensions.DampedVelocity" in line, line
    for trust in (
        ["--trust-target", "my_extensions.DampedVelocity"],
        ["--trust-target", "my_extensions."],
        ["--searchpath", EXAMPLE / "conf"],
    ):
        status, out, err = audit(job_dir, *trust, capsys=capsys)
        assert status == 0, (trust, out + err)
        assert "audit passed" in out
    # a module prefix trusts that module's own objects, not what it imported from elsewhere
    edit_config(job_dir, lambda c: c["predictor"].update(_target_="my_extensions.np.save"))
    status, out, err = audit(job_dir, "--trust-target", "my_extensions.", capsys=capsys)
    assert status == 2 and "my_extensions.np.save" in one_line_error(err), out + err


@pytest.mark.parametrize("bad", ["my_pkg..X", "1pkg.X", "", "my-pkg.X"])
def test_a_malformed_trust_target_is_refused(received, bad, capsys):
    status, out, err = audit(received, "--trust-target", bad, capsys=capsys)
    assert status == 2 and "--trust-target" in err, out + err


# --------------------------------------------------------------------------- item 3: paths


class FifoWatch:
    """A FIFO outside the folder whose writer notes whether anything opened it for reading
    (an opened FIFO then reads 4 bytes and ends)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        os.mkfifo(path)
        self.opened = threading.Event()
        self.done = False
        self.thread = threading.Thread(target=self._write, daemon=True)
        self.thread.start()

    def _write(self) -> None:
        fd = os.open(self.path, os.O_WRONLY)  # blocks until a reader opens the FIFO
        if not self.done:
            self.opened.set()
        try:
            os.write(fd, b"data")
        except BrokenPipeError:
            pass
        finally:
            os.close(fd)

    def close(self) -> bool:
        """Whether anything opened the FIFO before now; releases the writer."""
        self.done = True
        was = self.opened.is_set()
        reader = os.open(self.path, os.O_RDONLY | os.O_NONBLOCK)
        self.thread.join(5)
        os.close(reader)
        return was


_OPENED: list[str] | None = None  # paths Python opened while a test watches (audit hook)


def _note_opens(event: str, args: tuple) -> None:
    if event == "open" and _OPENED is not None and isinstance(args[0], str | bytes | os.PathLike):
        _OPENED.append(os.path.realpath(os.fsdecode(args[0])))


def opened_while(call) -> tuple[object, list[str]]:
    """(what ``call()`` returns, the paths opened from Python meanwhile)."""
    global _OPENED
    if not getattr(opened_while, "hooked", False):
        sys.addaudithook(_note_opens)
        opened_while.hooked = True
    _OPENED = []
    try:
        return call(), list(_OPENED)
    finally:
        _OPENED = None


def test_paths_in_provenance_leading_out_of_the_folder_are_never_opened(received, capsys):
    """Files outside the folder, listed with their true SHA-256 in a case's provenance (and
    the provenance re-hashed in the manifest): a mismatch naming each, and none is opened."""
    outside = received.parent
    relative, absolute = outside / "passwd", outside / "hostname"
    relative.write_text("root:x:0:0")
    absolute.write_text("vm")
    provenance = received / "provenance" / "00001.json"
    record = json.loads(provenance.read_text())
    record["artefacts"]["../passwd"] = file_sha256(relative)
    record["artefacts"][str(absolute)] = file_sha256(absolute)
    provenance.write_text(json.dumps(record))
    manifest = json.loads((received / "manifest.json").read_text())
    manifest["artefacts"]["../../received/passwd"] = file_sha256(relative)
    (received / "manifest.json").write_text(json.dumps(manifest))
    rehash(received, "provenance/00001.json")
    (status, out, err), opened = opened_while(lambda: audit(received, capsys=capsys))
    assert str(relative) not in opened and str(absolute) not in opened, out + err
    assert status == 1, out + err
    assert "MISMATCH: provenance/00001.json: lists '../passwd', a path outside the job " \
           "folder (not read)" in out  # fmt: skip
    assert f"lists '{absolute}', a path outside the job folder" in out
    assert "MISMATCH: manifest.json: lists '../../received/passwd', a path outside" in out
    assert "Traceback" not in out + err


def test_listed_names_the_system_cannot_look_up_are_mismatch_lines(received, capsys):
    """A NUL byte or a name too long for the system, listed by a provenance record and the
    manifest: mismatch lines, not an audit that stops."""
    provenance = received / "provenance" / "00002.json"
    record = json.loads(provenance.read_text())
    record["artefacts"]["cases/\x00.parquet"] = "0" * 64
    record["artefacts"]["a" * 5000] = "0" * 64
    provenance.write_text(json.dumps(record))
    manifest = json.loads((received / "manifest.json").read_text())
    manifest["artefacts"]["b" * 5000] = "0" * 64
    (received / "manifest.json").write_text(json.dumps(manifest))
    status, out, err = audit(received, capsys=capsys)
    assert status == 1, out + err
    assert "provenance/00002.json: lists 'cases/\\x00.parquet', a path outside" in out, out
    assert "provenance/00002.json: lists 'aaaa" in out and "not a usable path" in out, out
    assert "manifest.json: lists 'bbbb" in out, out


def test_symbolic_links_leading_out_of_the_folder_are_never_followed(received, capsys):
    outside = received.parent
    log, merged = FifoWatch(outside / "log_fifo"), FifoWatch(outside / "merged_fifo")
    (received / "logs" / "case_00000.mcap").unlink()
    (received / "logs" / "case_00000.mcap").symlink_to(log.path)
    (received / "steps.parquet").unlink()
    (received / "steps.parquet").symlink_to(merged.path)
    (received / "logs" / "extra.mcap").symlink_to("/etc/hostname")
    try:
        status, out, err = audit(received, capsys=capsys)
    finally:
        opened = [log.close(), merged.close()]
    assert opened == [False, False], out + err
    assert status == 1, out + err
    for name in ("logs/case_00000.mcap", "steps.parquet", "logs/extra.mcap"):
        assert f"MISMATCH: {name}: a symbolic link leading out of the job folder" in out, name
    assert "Traceback" not in out + err


# --------------------------------------------------------------------------- item 8: damage


def _flip_in_metadata(path: Path) -> None:
    """Flip a byte of the pandas metadata (the JSON the table's frame is rebuilt from)."""
    data = bytearray(path.read_bytes())
    at = data.rindex(b'"pandas_version"')
    data[at + 3] = 0xFF
    path.write_bytes(bytes(data))


def _flip_midway(path: Path) -> None:
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))


@pytest.mark.parametrize(
    ("name", "damage"),
    [
        ("steps.parquet", _flip_in_metadata),
        ("steps/00002.parquet", _flip_in_metadata),
        ("cases.parquet", _flip_in_metadata),
        ("cases/00001.parquet", _flip_in_metadata),
        ("steps.parquet", _flip_midway),
        ("steps/00002.parquet", _flip_midway),
    ],
)
def test_a_damaged_table_is_a_mismatch_line_not_a_stop(received, name, damage, capsys):
    damage(received / name)
    status, out, err = audit(received, capsys=capsys)
    assert status == 1, out + err
    assert "could not continue" not in err and "Traceback" not in out + err
    named = [line for line in out.splitlines() if line.startswith("MISMATCH") and name in line]
    assert named, out
    assert "audit FAILED" in out.splitlines()[-1]
