import sys

from ghost_tasks.cli import main

sys.exit(main())
