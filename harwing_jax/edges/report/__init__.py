"""The report of ``harwing reproduce``, one module per section in the order a reader meets
them: the paper's numbers and the benchmarks (:mod:`.paper`), the control rows
(:mod:`.control`), the eigenvalue sweeps (:mod:`.sweeps`), the time histories
(:mod:`.time_histories`), the stability maps (:mod:`.maps`), the optimised passive design
(:mod:`.design`) and the dampers placed for the semi-active boundary (:mod:`.semi_active`);
:mod:`.table` formats the comparison rows, :mod:`.writer` writes report.md and report.html,
and :mod:`.reproduce` runs the stages."""
