"""The largest seed and sample budget accepted, one definition for the CLI and checks files.

Its own module, importing nothing, so that the CLI's parser (`sdlcs --help`) loads neither
`_checks` nor SciPy (`_checks` imports the sequential test).
"""

#: Largest seed (`jax.random.key` takes a C long) and budget accepted in a checks file.
MAX_SEED = 2**63 - 1
MAX_SAMPLES = 10**12
