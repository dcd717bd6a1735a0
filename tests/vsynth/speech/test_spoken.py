"""Text as a person reads it: numbers, abbreviations and symbols in words."""

import pytest

from vsynth.speech import normalise_text
from vsynth.speech.spoken import say_number, spoken_text


@pytest.mark.parametrize("text, said", [
    # the cases
    ("Dr. Lee is here.", "Doctor Lee is here."),
    ("It is 3.5 metres.", "It is three point five metres."),
    ("In 2026 we moved.", "In twenty twenty-six we moved."),
    # titles and abbreviations; a full stop that also ends the sentence stays
    ("She lives on Elm Dr. He does not.", "She lives on Elm Drive. He does not."),
    ("Ask Mr. and Mrs. Jones, or Prof. Smith.",
     "Ask Mister and Missus Jones, or Professor Smith."),
    ("St. Paul lives on Main St.", "Saint Paul lives on Main Street."),
    ("Fruit, e.g. apples, etc.", "Fruit, for example apples, et cetera."),
    ("Cats vs. dogs, room No. 5 and #3.", "Cats versus dogs, room number five and number three."),
    # numbers
    ("1,250 people, -4 degrees, the 2nd and 21st", "one thousand two hundred and fifty "
     "people, minus four degrees, the second and twenty-first"),
    ("50% of 1/2 and 3/4 and 2/3", "fifty percent of one half and three quarters and two "
     "thirds"),
    ("the 1990s, the 80s and the '60s", "the nineteen nineties, the eighties and the sixties"),
    ("from 1990-1995", "from nineteen ninety to nineteen ninety-five"),
    ("1905, 1900, 2005, 2000, 3000, 007", "nineteen oh five, nineteen hundred, two thousand "
     "and five, two thousand, three thousand, zero zero seven"),
    # money, times, units, symbols
    ("$3.50, $1, €0.99 and £5 million", "three dollars and fifty cents, one dollar, "
     "ninety-nine cents and five million pounds"),
    ("at 9:30, 10:00 a.m., 7:05pm or 6 p.m.", "at nine thirty, ten ay em, seven oh five pee "
     "em or six pee em."),
    ("5 km at 60 mph, 1 km", "five kilometres at sixty miles per hour, one kilometre"),
    ("A & B + C = D @ home", "A and B plus C equals D at home"),
    # what needs no change is left as it is
    ("Bin blue at F2 now.", "Bin blue at F2 now."),
    ("The birch canoe slid on the smooth planks.", "The birch canoe slid on the smooth planks."),
])
def test_spoken_text(text, said):
    assert spoken_text(text) == said


def test_numbers():
    assert say_number("2026") == "twenty twenty-six"
    assert say_number("2026", year_ok=False) == "two thousand and twenty-six"
    assert say_number("3", ordinal=True) == "third"
    assert say_number("1,000,000") == "one million"


def test_spoken_text_reads_as_the_lexicon_words():
    """What the voice is given, the aligner and the duration model can read too."""
    assert normalise_text(spoken_text("Dr. Lee paid $3.50 in 2026.")) == [
        "doctor", "lee", "paid", "three", "dollars", "and", "fifty", "cents", "in", "twenty",
        "twenty", "six"]
