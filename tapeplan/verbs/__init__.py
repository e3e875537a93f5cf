"""verbs — one module per command (map, unroll, startpose, simulate, view, demo): read the
inputs, call the stages, write the files, return the ``--json`` summary.  Orchestration only.

May import every layer below it; the CLI (``tapeplan.cli``) only parses options and prints what
these return.
"""
