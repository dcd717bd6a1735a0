"""Speech front end: phone set, lexicon, alignment files, forced alignment, durations.

The flow: text -> :func:`normalise_text` -> :class:`Lexicon` pronunciations ->
:class:`DurationModel` -> timed phones (:func:`text_to_phones`); or a recording plus
transcript -> :func:`align_audio` (pocketsphinx forced alignment) -> timed phones.

Segments are :class:`Segment` named tuples ``(label, start_s, end_s)``.
"""

from vsynth.speech.align import SAMPLE_RATE, Aligner, Alignment, align_audio, prepare_words
from vsynth.speech.alignfiles import (
    phones_from_textgrid,
    read_align,
    read_lab,
    read_textgrid,
    write_align,
    write_lab,
    write_textgrid,
)
from vsynth.speech.audio import load_audio
from vsynth.speech.duration import (
    DurationModel,
    PhoneContext,
    contexts_for_words,
    contexts_from_alignment,
    default_durations,
    evaluate_durations,
    fit_corpus,
)
from vsynth.speech.frontend import text_to_phones, timed_phones
from vsynth.speech.inventory import format_inventory, phone_inventory
from vsynth.speech.lexicon import LETTER_NAMES, Lexicon, default_lexicon, pronounce
from vsynth.speech.phones import (
    ARPABET,
    MANNER,
    PHONES,
    SILENCES,
    VISEME_CLASSES,
    VISEMES,
    VOWELS,
    is_silence,
    normalise_phone,
)
from vsynth.speech.segments import Segment, check_segments, words_from_phones
from vsynth.speech.text import is_grid_sentence, normalise_text, number_to_words, year_to_words

__all__ = [
    "ARPABET", "Aligner", "Alignment", "DurationModel", "LETTER_NAMES", "Lexicon", "MANNER",
    "PHONES", "PhoneContext", "SAMPLE_RATE", "SILENCES", "Segment", "VISEMES",
    "VISEME_CLASSES", "VOWELS", "align_audio", "check_segments", "contexts_for_words",
    "contexts_from_alignment", "default_durations", "default_lexicon", "evaluate_durations",
    "fit_corpus", "format_inventory",
    "is_grid_sentence", "is_silence", "load_audio", "normalise_phone", "normalise_text",
    "number_to_words", "phone_inventory", "phones_from_textgrid", "prepare_words",
    "pronounce", "read_align", "read_lab", "read_textgrid", "text_to_phones",
    "timed_phones", "words_from_phones", "write_align", "write_lab", "write_textgrid",
    "year_to_words",
]
