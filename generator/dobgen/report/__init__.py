"""What a design says to its reader: report.md sections, the terminal lines and the plots.

``design`` writes report.md (Table 2 beside the paper, the loop that runs, the method's
sections), ``certificate``, ``convex``, ``robust``, ``population`` and ``tradeoff`` render
their sections and tables, and ``plots`` draws the paper's figures with matplotlib.
"""
