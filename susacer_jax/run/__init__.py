"""The run layer, between the algorithms and the tools: a run's plan (``plan``), the compiled programs the loop
drives (``programs``: one run, or a sweep's points vmapped), the one training loop (``loop``), its folder
(``folder``, and ``records`` to read one back), checkpoints (``checkpoint``), console and TensorBoard logging
(``logger``), evaluation (``evaluation``), a run's trained policy read back (``policy``, ``viewer``) and where
results came from (``provenance``). ``train``, ``sweep``, ``evaluate``, ``render``, ``campaign`` and ``report``
are command lines over it."""
