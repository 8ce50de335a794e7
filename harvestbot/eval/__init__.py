"""The paper's field evaluation (sections 10-11, Tables 2-4) reproduced in the simulator.

- ``configs``: the two configurations compared (``paper``: what the paper's robot did;
  ``harvestbot``: every improvement the project has);
- ``protocol``: the trials (the paper's number of targets per growth type, the cycle-time test
  areas) and the paper's own figures;
- ``trial``: one trial in a fresh simulated robot, reduced to plain data;
- ``tally``: the three tables from the trials;
- ``runner``: trials in parallel processes, results identical whatever the number of workers;
- ``report``: the self-contained HTML page (``svg`` draws its plots).

Run it with ``harvestbot eval`` (docs/evaluation.md).
"""
