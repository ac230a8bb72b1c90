"""Running episodes, results, robot time, Table I."""
