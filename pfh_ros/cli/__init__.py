"""The command-line tools: each parses its arguments, calls the core and writes the result.

``pfh-sim`` (:mod:`.sim`), ``pfh-analyze`` (:mod:`.analyze`), ``pfh-bag`` (:mod:`.bag`) and
``pfh-experiment`` (:mod:`.experiment`).
"""
