"""`python -m flows dataset|relabel|train|evaluate ...`"""

import sys

from flows.cli import main

sys.exit(main())
