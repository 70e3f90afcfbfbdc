"""The job worker: claims jobs from the database and runs them on a cell."""
