"""Speed and quality measurements of ff-gym, each a module run as ``python -m benchmarks.NAME``
that prints its results as JSON; with ``--doc`` it also writes ``docs/results/NAME.json``
(`benchmarks.publish`) and the docs are rendered from those files (`benchmarks.regenerate`)."""
