"""The mutation score per module from mutmut's results (``bash tests/mutation/run.sh``).

Prints, per module of the given mutant-name globs, the mutants killed (including timeouts and
the ones the type checker or a segfault caught), survived, with no test reaching them, and not
yet checked, the score killed / (killed + survived + no tests), and the survivors by name.
"""

from __future__ import annotations

import fnmatch
import subprocess
import sys
from collections import Counter, defaultdict

KILLED = {"killed", "timeout", "caught by type check", "segfault"}


def main(globs: list[str]) -> int:
    out = subprocess.run([sys.executable, "-m", "mutmut", "results", "--all", "true"],
                         capture_output=True, text=True, check=True).stdout
    counts: dict[str, Counter[str]] = defaultdict(Counter)
    survivors: dict[str, list[str]] = defaultdict(list)
    for line in out.splitlines():
        name, sep, status = line.strip().rpartition(": ")
        if not sep or (globs and not any(fnmatch.fnmatchcase(name, g) for g in globs)):
            continue
        module = name.split(".x", 1)[0]
        counts[module]["killed" if status in KILLED else status] += 1
        if status in ("survived", "no tests"):
            survivors[module].append(f"{name} ({status})")
    for module, c in sorted(counts.items()):
        tested = c["killed"] + c["survived"] + c["no tests"]
        score = f"{100 * c['killed'] / tested:.1f} %" if tested else "-"
        print(f"{module}: {c['killed']} killed, {c['survived']} survived, "
              f"{c['no tests']} no tests, {c['not checked']} not checked; score {score}")
        for s in survivors[module]:
            print(f"    {s}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
