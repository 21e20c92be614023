"""What every command needs around the work: progress, threads, output folders, run-time files.

``command`` runs a command body (shared options, progress reporter, thread pinning, caught
warnings, one exit code per error), ``progress`` is the reporting channel library code uses
without printing, ``threads`` pins BLAS/OpenMP threads, ``outdir`` and ``folders`` write output
directories without ever touching a user's file, ``resources`` is the one place that knows
where run-time files and caches live, and ``provision`` is ``dobgen setup``.
"""
