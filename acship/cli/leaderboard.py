"""``acship leaderboard SCENARIOS --out DIR``: thin; the scoring is acship.leaderboard."""


def add_parser(sp, sub, examples, plugin, quiet) -> None:
    """The ``leaderboard`` sub-command's parser."""
