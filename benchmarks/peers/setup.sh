#!/usr/bin/env bash
# The peers' own virtual environment: PySPH 1.0b2 (serial, Cython backend) for
# benchmarks/peers/pysph_dam_break.py. Usage: bash benchmarks/peers/setup.sh
#   PYTHON=python3.11   the interpreter to make it with (default python3; tested with 3.11.7)
#   PEERS_VENV=DIR      where to make it (default benchmarks/peers/.venv)
# Needs a C++ compiler (PySPH compiles its kernels at run time too). The versions are the
# ones this was built and checked with; PySPH 1.0b2 builds only without build isolation,
# against the numpy/Cython installed first.
set -euo pipefail
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
VENV="${PEERS_VENV:-$HERE/.venv}"
PY="${PYTHON:-python3}"
"$PY" -m venv "$VENV"
"$VENV/bin/python" -m pip install --upgrade "pip==26.3.1" "setuptools==84.2.1" "wheel==0.48.0"
"$VENV/bin/python" -m pip install "numpy==2.4.6" "cython==3.3.2" "mako==1.4.3" \
    "cyarray==1.2" "compyle==0.9.1" "pytools==2026.1.1" "beaker==1.14.1"
"$VENV/bin/python" -m pip install --no-build-isolation "pysph==1.0b2"
"$VENV/bin/python" -c "import pysph, compyle, cyarray, numpy, Cython; \
print('pysph', pysph.__version__, 'compyle', compyle.__version__, 'cyarray', cyarray.__version__, \
'numpy', numpy.__version__, 'cython', Cython.__version__)"
