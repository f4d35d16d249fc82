"""Real robots: drivers beside sim/, under the same import rules (they never import sim/).

`bcap/`: DENSO's b-CAP protocol (the wire format so far; `bcap/protocol.py`)."""
