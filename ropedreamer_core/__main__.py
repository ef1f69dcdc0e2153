import sys

from ropedreamer_core.cli import main

sys.exit(main())
