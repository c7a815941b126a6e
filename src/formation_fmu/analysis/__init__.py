"""What a run's rows mean: formation metrics, figures, summary.json."""
