"""Jobs: what clients ask for (params per kind), the queue in the database, evaluation tables."""
