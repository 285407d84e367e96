"""Reporting: what is computed from episodes and shown to a reader.

stats (summaries, paired bootstrap CIs, regret), tables (Markdown/LaTeX tables), plots (the paper's figures),
diagrams (Fig. network, traced from the nets), video (an episode with its belief and step size), competence (the
policies against the privileged scripted drivers: the warm-start gate), claims (every
claim of the paper tested on the result files). Imports ``colalib.adapt`` and below.
"""
