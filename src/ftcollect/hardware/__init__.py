"""Real robots and sensors in their own protocols, each with an emulator that speaks it;
beside sim/ and under the same import rules (they never import sim/).

`bcap/`: DENSO's b-CAP (the wire format so far); `netft/`: ATI Net F/T over UDP (RDT);
`robotiq/`: Robotiq FT 300 over serial; `sample.py`: a sensor's latest sample."""
