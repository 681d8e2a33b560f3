"""`groundstation analyze`: logs (tlog, MCAP, results.json) onto one time base, lambda_2 and events
over time, one writer per output (JSON, Parquet/CSV, figures, report)."""
