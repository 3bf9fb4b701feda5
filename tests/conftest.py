import os

# Tests never render; keep BLAS single-threaded so two CPU-heavy tests don't fight over 2 cores.
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")
