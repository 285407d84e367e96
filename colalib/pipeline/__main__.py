"""``python -m colalib.pipeline``: the stage runner's command line (``colalib.pipeline.runner``)."""

import sys

from colalib.pipeline.runner import main

sys.exit(main())
