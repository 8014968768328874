"""`front-render evaluate`: the consumers' metrics (AP, mesh F1, PQ, depth, PRQ, InstPIFu's object metric)."""
