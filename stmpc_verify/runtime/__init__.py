"""The runtime side: the closed loop (:mod:`.ocp`, :mod:`.trigger`, :mod:`.controllers`,
:mod:`.simulate`, :mod:`.simlog`, :mod:`.compare`).

It imports only :mod:`stmpc_verify.core`: a certified design reaches it as a plain
:class:`~stmpc_verify.core.design.Design` (docs/architecture.md §2).
"""
