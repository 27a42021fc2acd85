import os

# Deterministic and quiet for tests; torch threads would fight the two cores otherwise.
os.environ.setdefault("OMP_NUM_THREADS", "1")
