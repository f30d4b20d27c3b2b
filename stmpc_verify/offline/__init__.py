"""The offline side's entry points that produce a :class:`~stmpc_verify.core.design.Design`.

The runtime never imports this package; the CLI layer asks it for a design and hands the
design to the runtime as data.
"""
