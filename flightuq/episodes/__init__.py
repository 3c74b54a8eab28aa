"""Episodes: the `Episode` record, the loops that fly them, their summaries, comparisons and fields."""
