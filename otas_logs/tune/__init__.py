"""``otas-logs tune``: a local web page for choosing prompts over a sample of an annotated log.

- ``session``: the sample, its scoring and the saved ``--classes`` file (no web framework);
- ``server``: the Flask app on 127.0.0.1 and the page in ``static/``.
"""
