"""The numeric profile (hocbf_swarm/numerics.py): set before numpy loads, kept when the user
set it, left alone once numpy is loaded, and the same in a child process as here."""

from __future__ import annotations

import json
import os
import subprocess
import sys

from hocbf_swarm import numerics

PROBE = "import json, hocbf_swarm; from hocbf_swarm import numerics; print(json.dumps(numerics.profile()))"


def test_this_process_and_its_children_compute_under_the_reference_profile():
    here = numerics.profile()
    assert here["reference"], here  # the pytest plugin imported hocbf_swarm before numpy
    assert not any(f.startswith(("AVX512", "X86_V4")) for f in here["numpy_simd"])
    child = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, check=True, timeout=60)
    assert json.loads(child.stdout) == here


def test_a_users_own_choice_stands_and_numpy_loaded_first_is_left_alone():
    clean = {k: v for k, v in os.environ.items() if k not in numerics.reference_environment()}
    mine = subprocess.run([sys.executable, "-c", "import os, hocbf_swarm; print(os.environ['OPENBLAS_CORETYPE'])"],
                          capture_output=True, text=True, check=True, timeout=60,
                          env={**clean, "OPENBLAS_CORETYPE": "Prescott"})
    assert mine.stdout.strip() == "Prescott"
    late = subprocess.run([sys.executable, "-c", "import numpy, os; from hocbf_swarm import numerics; "
                           "print(numerics.apply(), 'OPENBLAS_CORETYPE' in os.environ)"],
                          capture_output=True, text=True, check=True, timeout=60, env=clean)
    assert late.stdout.split() == ["False", "False"]
    native = subprocess.run([sys.executable, "-c", "import os, hocbf_swarm; print('OPENBLAS_CORETYPE' in os.environ)"],
                            capture_output=True, text=True, check=True, timeout=60,
                            env={**clean, numerics.OPT_OUT: "1"})
    assert native.stdout.strip() == "False"
