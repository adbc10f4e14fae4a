"""Command-line tools: train stages and the pipeline, search mentors, evaluate, analyse, plot, export."""
