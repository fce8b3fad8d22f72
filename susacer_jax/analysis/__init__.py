"""What a finished run's records mean: its scores (final return, AULC) and the statistics over seeds that the
report and the campaign read."""
