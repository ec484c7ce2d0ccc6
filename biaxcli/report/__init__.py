"""``biax report`` and ``biax export``: what a researcher reads and cites from a run.

* :mod:`.fields` -- local fields (physics, no I/O): grid measurement cells (average stress,
  porosity, coordination, best-fit strain) and coarse-grained continuous fields;
* :mod:`.band` -- shear-band detection from the local shear-strain field;
* :mod:`.snapshots` -- what the load stage records for the local-field history;
* :mod:`.data` -- reading a run's states (checkpoints, snapshots) for the report;
* :mod:`.summary` -- ``summary.json`` (:func:`summary.summarize`, a stable entry point);
* :mod:`.figures` -- the PNG figures (matplotlib, Agg);
* :mod:`.page` -- ``report.md`` and the report driver;
* :mod:`.export` -- particles and contacts as VTK / CSV for ParaView.

Keys, definitions and sources: ``docs/report.md``.  Importing this package is cheap (no
matplotlib).
"""
