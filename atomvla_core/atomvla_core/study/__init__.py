"""The findings study and the result tables: cells (one record per row, task, setting and seed
range), paired statistics that respect shared seeds, and the tables of docs/results.md."""
