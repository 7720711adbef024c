"""Reports of an evaluation: Markdown / rich tables (:mod:`~denserradar.report.tables`) and PNG
figures (:mod:`~denserradar.report.figures`, matplotlib imported lazily, Agg canvas)."""
