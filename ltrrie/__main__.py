import sys

from ltrrie.cli import main

sys.exit(main())
