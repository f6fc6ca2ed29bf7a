"""tcstereo_cli/wording.py: counts and the words that agree with them."""

from tcstereo_cli.wording import inflect, plural


def test_plural_and_inflect_make_a_word_agree_with_its_count() -> None:
    assert [plural(n, "frame") for n in (0, 1, 2)] == ["0 frames", "1 frame", "2 frames"]
    assert (plural(1, "match", "matches"), plural(2, "match", "matches")) == ("1 match", "2 matches")
    assert (inflect(1, "is", "are"), inflect(3, "is", "are")) == ("is", "are")
