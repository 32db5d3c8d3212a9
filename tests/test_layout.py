"""Architecture rules: visslam never imports simgen (simgen may use visslam)."""

from __future__ import annotations

import subprocess
import sys

import pytest

CHECK = """
import importlib, pkgutil, sys
import visslam
for m in pkgutil.walk_packages(visslam.__path__, "visslam."):
    importlib.import_module(m.name)
leaked = sorted(n for n in sys.modules if n == "simgen" or n.startswith("simgen."))
print(len([n for n in sys.modules if n.startswith("visslam")]), leaked)
sys.exit(1 if leaked else 0)
"""


@pytest.mark.slow
def test_visslam_never_imports_simgen():
    proc = subprocess.run([sys.executable, "-c", CHECK], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    n_modules = int(proc.stdout.split()[0])
    assert n_modules > 20  # every module was imported, so the check saw the whole package
