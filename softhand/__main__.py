import sys

from softhand.cli import main

sys.exit(main())
