import sys

from ghost_cli import main

sys.exit(main())
