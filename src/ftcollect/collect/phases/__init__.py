"""The phases recipes are made of, each a plain function over the Episode and a small state:

- moves.py: planned moves (the approach to the start, free-space motions) and the still,
  hands-off hold that tares the F/T sensor;
- force.py: under force control, pressing onto a surface, holding under a changing
  reference, sliding, lifting off, and complying with a guiding hand;
- insertion.py: pin insertion, lowering onto the hole, descend/align/insert, retracting.
"""
