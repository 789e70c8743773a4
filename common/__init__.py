"""What every layer may import and that imports no layer: the strict parameter base
(``params``), numba's source-keyed cache folder (``jit_cache``) and the source hash behind it
and behind the run engine's unit keys (``source_key``), and row copies for compiled code
(``jit_copy``)."""
