"""The paper's Table I (ours vs Platt's convex RHC, with peers): the same as `beliefplan table`.

.venv/bin/python benches/table1.py [--quick] [--peers slsqp,ipopt] [--memory] [--json F] [--markdown F] [--plot F]
"""

import sys

from beliefplan.table import main

if __name__ == "__main__":
    sys.exit(main())
