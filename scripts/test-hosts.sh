#!/usr/bin/env bash
# The tests of the hosts built from source, OMSimulator and fmusim (docs/importing.md): not
# part of CI (OMSimulator takes about 15 min to build on 2 cores and CI has no network to get
# the sources).  Builds the tools first when needed (scripts/build-hosts.sh, from the cache's
# git repositories; nothing is fetched), then runs their tests with FORMATION_HOSTS_REQUIRED=1:
# here a tool that is not built fails its tests instead of skipping them.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/build-hosts.sh
. scripts/setup-env.sh
python -m pip install -q -e '.[test]'
FORMATION_HOSTS_REQUIRED=1 python -m pytest -q -s tests/test_omsimulator.py \
  tests/test_single_fmu_hosts.py "$@"
