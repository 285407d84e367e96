"""The generated blocks of README.md and docs/ (``tools/update_readme.py``), one module per group of documents."""
