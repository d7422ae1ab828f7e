"""The versioned numba cache (``icp_pipeline.numba_cache``): a kernel that calls a kernel of
another module is compiled afresh when that module changes; numba's own cache keeps it stale."""

import os
import subprocess
import sys
import textwrap

import pytest

from icp_pipeline import numba_cache
from icp_pipeline.numba_cache import sources_digest

MODULE = numba_cache.__file__

CALLEE = "from numba import njit\n\n@njit(cache=True)\ndef value():\n    return {}\n"
CALLER = textwrap.dedent(
    """
    from numba import njit
    from {package}.callee import value

    @njit(cache=True)
    def twice():
        return 2 * value()
    """
)


def make_package(root, name, versioned):
    package = root / name
    package.mkdir()
    # the module alone, not icp_pipeline (whose import sets the cache folder of its own kernels)
    init = textwrap.dedent(
        f"""
        import importlib.util
        from pathlib import Path
        spec = importlib.util.spec_from_file_location("numba_cache", {str(MODULE)!r})
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        module.use_versioned_cache(Path(__file__).parent)
        """
    )
    (package / "__init__.py").write_text(init if versioned else "")
    (package / "callee.py").write_text(CALLEE.format(1))
    (package / "caller.py").write_text(CALLER.format(package=name))
    return package


def run(root, name):
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["PYTHONPATH"] = os.pathsep.join([str(root), *sys.path])
    code = f"from {name}.caller import twice; print(twice())"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    return int(out.stdout)


@pytest.mark.parametrize("versioned", [True, False])
def test_a_changed_callee_is_compiled_afresh_only_with_the_versioned_cache(tmp_path, versioned):
    name = f"pkg_{'versioned' if versioned else 'plain'}"
    package = make_package(tmp_path, name, versioned)
    assert run(tmp_path, name) == 2
    before = sources_digest(package)
    (package / "callee.py").write_text(CALLEE.format(5))  # only the callee's module changes
    assert sources_digest(package) != before
    # numba's own cache checks the caller's file alone and runs the old callee (the hazard)
    assert run(tmp_path, name) == (10 if versioned else 2)


def test_the_package_uses_its_versioned_folder_unless_the_user_sets_one(tmp_path):
    code = "import icp_pipeline, numba; print(numba.config.CACHE_DIR)"
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.stdout.strip().endswith(f"numba-{sources_digest()}"), out.stderr
    env["NUMBA_CACHE_DIR"] = str(tmp_path)
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.stdout.strip() == str(tmp_path), out.stderr
