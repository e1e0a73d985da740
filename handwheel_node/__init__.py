"""Driver's command: reference profiles and pre-filter (cores), browser console and node adapter."""
