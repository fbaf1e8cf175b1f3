"""What a user reads: the report page, figures, the explorer and the export of a design."""
