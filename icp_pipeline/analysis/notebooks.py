"""Headless execution of the analysis notebooks (jupytext percent-format ``.py`` files).

A notebook takes its inputs from a cell tagged ``parameters`` (``# %% tags=["parameters"]``); the
runner adds a cell tagged ``injected-parameters`` right after it (papermill's convention) that
overrides them, executes the notebook in a fresh kernel of the *running* interpreter with the
Agg matplotlib backend, and saves the executed ``.ipynb``.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import jupytext
import nbformat
import zmq
from jupyter_client.kernelspec import KernelSpecManager
from jupyter_client.manager import AsyncKernelManager
from nbclient import NotebookClient

import icp_pipeline
from icp_pipeline.analysis.tables import VERIFY_ENV

__all__ = [
    "NOTEBOOKS",
    "OPT_IN_NOTEBOOKS",
    "STEP_NOTEBOOKS",
    "execute_notebook",
    "inject_parameters",
    "notebook_dir",
]

NOTEBOOKS: tuple[str, ...] = (
    "table1",
    "density",
    "per_case",
    "runtime",
    "coverage",
    "claims",
    "windows",
    "fallback",
)
"""Notebooks of ``analysis/`` in the order they run."""

OPT_IN_NOTEBOOKS = frozenset({"claims", "windows", "fallback"})
"""Notebooks run only when named in ``--only`` (they need the runs of their own experiment:
``claims`` reads ``-m experiment=claims``, ``windows`` the calibration-windows study,
``fallback`` ``-m experiment=fallback``)."""

STEP_NOTEBOOKS = frozenset({"density", "runtime", "coverage", "windows", "fallback"})
"""Notebooks that read ``steps.parquet`` besides ``cases.parquet``."""

_PACKAGE_ROOT = Path(icp_pipeline.__file__).resolve().parent


def notebook_dir() -> Path:
    """The repository's ``analysis/`` folder (the notebooks are not part of the wheel).

    Raises
    ------
    FileNotFoundError
        If the package does not sit in a source checkout holding ``analysis/``.
    """
    folder = _PACKAGE_ROOT.parent / "analysis"
    if not folder.is_dir():
        raise FileNotFoundError(
            f"{folder}: the analysis notebooks live in the repository's analysis/ folder, which "
            "is not here (an installed wheel has no notebooks): run from a source checkout"
        )
    return folder


def inject_parameters(nb: nbformat.NotebookNode, params: Mapping[str, Any]) -> None:
    """Add a cell assigning ``params`` after the ``parameters`` cell (first cell if none).

    Parameters
    ----------
    nb : nbformat.NotebookNode
        Notebook, modified in place.
    params : mapping of str to a value with a Python literal ``repr``
        Names and values to assign.
    """
    lines = ["# Parameters injected by python -m icp_pipeline.analysis"]
    lines += [f"{name} = {value!r}" for name, value in params.items()]
    cell = nbformat.v4.new_code_cell("\n".join(lines))
    cell.metadata["tags"] = ["injected-parameters"]
    where = next(
        (
            k + 1
            for k, c in enumerate(nb.cells)
            if "parameters" in c.get("metadata", {}).get("tags", [])
        ),
        0,
    )
    nb.cells.insert(where, cell)


def _kernel_manager() -> AsyncKernelManager:
    """A kernel manager for ipykernel in this very interpreter.

    With no kernel folder to search, jupyter_client falls back to ipykernel's built-in
    ``python3`` spec, whose command is ``sys.executable -m ipykernel_launcher``: neither a
    user-level kernelspec nor the ``python`` on PATH can swap the interpreter.
    """
    return AsyncKernelManager(
        kernel_name="python3",
        kernel_spec_manager=KernelSpecManager(kernel_dirs=[]),
        # CurveZMQ keys for the local TCP sockets when libzmq has them (ipykernel declares support)
        transport_encryption="auto" if zmq.has("curve") else "disabled",
    )


def execute_notebook(
    source: str | Path,
    params: Mapping[str, Any],
    out_dir: str | Path,
    *,
    timeout: int = 600,
) -> tuple[Path, Exception | None]:
    """Execute one notebook with ``params`` injected and save it as ``out_dir/<name>.ipynb``.

    The kernel runs in ``out_dir`` with ``MPLBACKEND=Agg`` and this package first on its path.

    Parameters
    ----------
    source : str or Path
        Jupytext percent-format ``.py`` notebook.
    params : mapping
        Values injected after the ``parameters`` cell.
    out_dir : str or Path
        Output folder (must exist).
    timeout : int
        Seconds allowed per cell.

    Returns
    -------
    tuple of (Path, Exception or None)
        The executed notebook written (also when a cell failed, up to that cell) and the error
        raised by the failing cell, if any.
    """
    source, out_dir = Path(source), Path(out_dir)
    nb = jupytext.read(source)
    inject_parameters(nb, params)
    env = dict(os.environ)
    env["MPLBACKEND"] = "Agg"
    env.pop(VERIFY_ENV, None)
    if params.get("VERIFY") == "warn":  # --unverified: every notebook's load_runs says so
        env[VERIFY_ENV] = "warn"
    env["PYTHONPATH"] = os.pathsep.join(
        filter(None, [str(_PACKAGE_ROOT.parent), env.get("PYTHONPATH")])
    )
    env.setdefault("PYDEVD_DISABLE_FILE_VALIDATION", "1")  # silences a debugger notice
    client = NotebookClient(
        nb,
        km=_kernel_manager(),
        timeout=timeout,
        resources={"metadata": {"path": str(out_dir)}},
    )
    error = None
    try:
        client.execute(env=env, cleanup_kc=True)  # shut the kernel down (we own its manager)
    except Exception as err:  # CellExecutionError, DeadKernelError, CellTimeoutError, ...
        error = err
    target = out_dir / f"{source.stem}.ipynb"
    nbformat.write(nb, target)
    return target, error
