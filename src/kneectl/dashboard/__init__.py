"""The live dashboard (``kneectl run --dashboard``, ``kneectl dashboard --lsl NAME``).

Above the runtime: it reads a run's log as the loop writes it (:mod:`.feed`) and serves a page
in the browser (:mod:`.server`, ``kneectl[dashboard]``). Nothing below imports it.
"""
