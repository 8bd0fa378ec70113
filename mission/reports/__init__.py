"""Reports made from a run directory for people: the as-built as CSV, DXF and HTML
(``as_built``). A new report goes here."""
