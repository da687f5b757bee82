import sys

from vtxo_validate.cli import main

sys.exit(main())
