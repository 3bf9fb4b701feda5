"""The paper's evaluation (Sec. V.C): :mod:`.protocol` (what is measured, :func:`~.protocol.evaluate` and the
report), :mod:`.ledger` (the record of finished episodes, which an evaluation resumes from) and :mod:`.backends`
(where the sets run: in-process, a process pool or Ray)."""
