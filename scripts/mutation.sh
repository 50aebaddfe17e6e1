#!/usr/bin/env bash
# Mutation testing of the equations of motion (tether_env/physics/core.py) and the reward of the compiled step
# (tether_env/envs/kernels.py: reward), with mutmut: a slow job, not part of the default test run.
#
#   bash scripts/mutation.sh [WORKDIR]
#
# Run it with the project's virtual environment active (pip install -e ".[dev]" brings mutmut and hypothesis).
# It copies the sources, the tests and pyproject.toml into WORKDIR (default: $TMPDIR/atmotether-mutation), so
# the checkout stays clean and can be edited while it runs, and runs mutmut there through
# scripts/mutmut_numba.py (the kernels run as plain Python, NUMBA_DISABLE_JIT=1). A second run in the same
# WORKDIR reuses the verdicts of unchanged functions. The files mutated and the tests run are [tool.mutmut] in
# pyproject.toml; MUTATION_CHILDREN (default 2) mutants run at once. The survivors, and why each is equivalent
# or which test kills it, are docs/mutation.md. At the end: WORKDIR/summary.md (verdicts per function, then the
# survivors), WORKDIR/results.txt (every mutant that did not die, with its status) and
# WORKDIR/mutants/mutmut-cicd-stats.json (the counts). `mutmut show NAME` (as `python -m scripts.mutmut_numba
# show NAME`, from WORKDIR) prints a mutant's diff.
set -euo pipefail

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
work=${1:-${TMPDIR:-/tmp}/atmotether-mutation}
children=${MUTATION_CHILDREN:-2}

mkdir -p "$work/scripts"
rm -rf "$work/tether_env" "$work/tests"
cp -r "$root/tether_env" "$root/tests" "$work/"
cp "$root/pyproject.toml" "$work/"
cp "$root/scripts/__init__.py" "$root/scripts/mutmut_numba.py" "$work/scripts/"
find "$work/tether_env" "$work/tests" -name __pycache__ -type d -prune -exec rm -rf {} +

cd "$work"
export PYTHONDONTWRITEBYTECODE=1
python -m scripts.mutmut_numba run --max-children "$children"
python -m scripts.mutmut_numba results > results.txt || true
python -m scripts.mutmut_numba export-cicd-stats
python -m scripts.mutmut_numba summary > summary.md
cat summary.md
echo "mutation testing done in $work: summary.md (verdicts per function, then the survivors), results.txt"
echo "(every mutant that did not die), mutants/mutmut-cicd-stats.json (the counts)"
