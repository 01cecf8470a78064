"""`make fuzz`: ≥ 1000 random valid scenes and random invalid inputs, outcome counts.

Runs tests/static/test_fuzz.py with MPDEM_FUZZ_EXAMPLES cases per property (default 1000), logs
every case and prints the counts: solved with all invariants, refusals each verified
independently (a contact that would open, re-proved by the dense mechanics check of
tests/mechanics.py; an answer outside the models' validity, re-measured on an accepting
run), invalid parameters refused by name, and the failures that must be zero: crashes, NaN
results, hangs, broken invariants or unverified refusals, accepted invalid input.
"""

import collections
import json
import os
import subprocess
import sys
import tempfile

n = os.environ.get("MPDEM_FUZZ_EXAMPLES", "1000")
log = tempfile.NamedTemporaryFile(prefix="fuzz.", suffix=".jsonl", delete=False).name
env = dict(os.environ, MPDEM_FUZZ_EXAMPLES=n, MPDEM_FUZZ_LOG=log)
rc = subprocess.call([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "tests/static/test_fuzz.py"], env=env)
counts = collections.Counter()
with open(log) as f:
    for line in f:
        d = json.loads(line)
        counts[(d["kind"], d["outcome"])] += 1
bad = {("valid", k) for k in ("crash", "nan", "hang", "invariant", "solver_error")} | {("invalid", "accepted")}
print(f"\nfuzz: {sum(counts.values())} cases ({n} requested per property), log {log}")
for key in sorted(counts):
    print(f"  {key[0]:8s} {key[1]:16s} {counts[key]:6d}{'   <-- must be 0' if key in bad else ''}")
print(f"  crashes {sum(counts[(k, o)] for k, o in counts if o == 'crash')}, NaN {counts[('valid', 'nan')]}, "
      f"hangs {counts[('valid', 'hang')]}")
sys.exit(rc or int(any(counts[k] for k in bad)))
