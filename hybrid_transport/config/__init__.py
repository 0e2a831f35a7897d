"""Configuration: scenario files, validated completely before anything runs, and the typed tables they are made of."""
