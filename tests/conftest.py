"""One torch thread per process: a second thread on a 2-core machine under load costs up to 50x."""

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import torch  # noqa: E402

torch.set_num_threads(1)
