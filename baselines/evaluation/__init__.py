"""Running and recording episodes: one episode, the Monte Carlo engine, and the results
files they write (summaries, CSV tables, markdown tables), each written whole."""
