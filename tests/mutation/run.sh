#!/usr/bin/env bash
# Mutation testing of the learning core, the rating transaction and the rooms where a bug loses
# data or lets someone in (mutmut; not part of tests/run.sh or CI): study/learners/power.py, raters.py,
# rewards.py, dmp.py, server.participants.throws.rate, the rate limits, the content security
# policies, the previous-throw statistics, the robot queue's claim and report, withdrawal and
# exclusion and the export's filters; each mutant against the fast tests of [tool.mutmut] in
# pyproject.toml that reach it.
# Results and the score per module: docs/mutation.md.
#
#   bash tests/mutation/run.sh                    # every module (about an hour on 2 cores)
#   bash tests/mutation/run.sh "study.raters*"    # one module (mutmut's mutant-name globs)
#   MUTMUT_CHILDREN=1 bash tests/mutation/run.sh  # fewer parallel test processes
set -euo pipefail
cd "$(dirname "$0")/../.."
venv=${VENV:-.venv}
[ -x "$venv/bin/mutmut" ] || "$venv/bin/python" -m pip install -q -e '.[test]'
targets=("$@")
if [ ${#targets[@]} -eq 0 ]; then
  targets=("study.learners.power*" "study.raters*" "study.rewards*" "study.dmp*"
           "server.participants.throws.x_rate*"
           # the rooms where a bug loses data or lets someone in (issue 27)
           "server.core.ratelimit*" "server.core.shared_limits*" "server.core.csp*"
           "study.previous_throw*" "server.participants.robot.x_claim*"
           "server.participants.robot.x_report*" "server.participants.robot.x__available*"
           "server.experimenter.participants*" "server.experimenter.export.x__query*")
fi
# mutmut runs the tests in its copy (mutants/): a PYTHONPATH to the work tree would test the
# unmutated code instead.
env -u PYTHONPATH "$venv/bin/mutmut" run --max-children "${MUTMUT_CHILDREN:-2}" "${targets[@]}" \
  || true  # mutmut exits non-zero when mutants survive; the summary below says which
env -u PYTHONPATH "$venv/bin/python" tests/mutation/score.py "${targets[@]}"
