"""``python -m s3d_sim serve|run ...`` (see ``s3d_sim.cli``)."""

import sys

from .cli import main

sys.exit(main())
