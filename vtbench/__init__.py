"""vtbench: offline evaluation and dataset toolkit for visuo-tactile in-hand 6D pose estimation."""

import logging

__version__ = "0.1.0"

# diagnostics go to the "vtbench" loggers; quiet unless an application (``vtbench -v``) shows them
logging.getLogger("vtbench").addHandler(logging.NullHandler())
