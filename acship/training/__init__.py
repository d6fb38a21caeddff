"""Training across episodes: ``train`` / ``evaluate`` episodes with the controller's state carried
(:mod:`episodes`, checkpoints written and read), and where an interrupted ``train`` resumes
(:mod:`checkpoints`).
"""
