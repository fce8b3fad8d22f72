"""What finished runs' records mean: a curve's scores (``scores``: final return, AULC), statistics over a handful of
seeds (``seed_statistics``), and runs grouped into settings with every number the report shows of a group
(``groups``). Nothing here reads a run folder (``run/records.py``) or lays out a table or figure (``report``)."""
