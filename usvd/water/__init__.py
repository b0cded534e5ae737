"""Water data: readings placed on the lake, stored, exported and summarised per sample."""
