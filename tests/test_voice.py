"""The voice interface with the real espeak-ng and pocketsphinx: the person's answers
are synthesized speech (espeak-ng's en-us voice at its default speed), converted to
16 kHz with sox, and recognised by the grammar of each question. What the person says
in the measurements (the in-grammar answers, the out-of-grammar speech) is listed in
tests/voice_phrases.py."""

from __future__ import annotations

import stat
import sys
import wave

import numpy as np
import pytest
from feeding_fakes import fake_backends, fake_confidences
from voice_phrases import GUESSES, IN_GRAMMAR, OUT_OF_GRAMMAR

from modularhil.events import QueryEvent
from modularhil.feeding.foods import FOODS, PLATES, SKILLS
from modularhil.feeding.pipeline import BiteAcquisition
from modularhil.feeding.plate import generate_plate
from modularhil.feeding.questions import (
    PROMPTS,
    PRONUNCIATIONS,
    VOCABULARY,
    PlateQuestions,
    corrected_output,
    normalise_food,
)
from modularhil.interfaces import Interface, InterfaceHuman, Question
from modularhil.interfaces.questionnaire import QUESTIONS
from modularhil.interfaces.voice import (
    COMMANDS,
    INSTALL_HINT,
    MIN_COVERAGE,
    MY_MISTAKE,
    NUMBERS,
    ON_TABLET,
    REPEAT,
    SAMPLE_RATE,
    SORRY,
    YES_OR_NO,
    MicrophoneSource,
    QueueSource,
    Recogniser,
    Speaker,
    VoiceInterface,
    VoiceUnavailable,
    build_grammar,
    confirmation,
    default_vocabulary,
    pcm_from_file,
    prepare,
)
from modularhil.querying import make_algorithm
from modularhil.recovery import RecoveryLoop
from modularhil.selectors import make_selector

ALL_FOODS = tuple(FOODS)


@pytest.fixture(scope="session")
def say(tmp_path_factory):
    """text -> the person saying it: 16 kHz PCM, synthesized once per session."""
    folder = tmp_path_factory.mktemp("speech")
    person = Speaker()  # the default voice
    cache: dict[str, bytes] = {}

    def utterance(text: str) -> bytes:
        if text not in cache:
            wav = person.to_wav(text, folder / f"{len(cache):03d}.wav")
            cache[text] = pcm_from_file(wav)
        return cache[text]

    return utterance


@pytest.fixture(scope="session")
def recogniser():
    return Recogniser(words=VOCABULARY)


@pytest.fixture
def robot(tmp_path):
    return Speaker(out_dir=tmp_path / "robot")


def voice(robot, recogniser, utterances, fallback=None):
    source = QueueSource(utterances)
    return VoiceInterface(
        robot, source, fallback=fallback, recogniser=recogniser, clock=source.clock
    ), source


def food_question(choices, guess=None):
    return Question(
        "b1-q1",
        "food",
        "food_type",
        PROMPTS["food"],
        tuple(choices),
        guess,
        {"food": guess},
        vocabulary=VOCABULARY,
        build=corrected_output,
    )


def skill_question(guess="skewer"):
    ctx = {"food": "rice", "box": [1.0, 2.0, 30.0, 40.0], "score": 1.0}
    return Question(
        "b1-q3",
        "skill",
        "skill",
        PROMPTS["skill"],
        SKILLS,
        "rice",
        {"skill": guess},
        context=ctx,
        vocabulary=VOCABULARY,
        build=corrected_output,
    )


def noise(seconds=1.5, rms=3000.0, seed=1):
    x = np.random.default_rng(seed).normal(0.0, rms, int(seconds * SAMPLE_RATE))
    return np.clip(x, -32768, 32767).astype("<i2").tobytes()


def silence(seconds=1.5):
    return bytes(2 * int(seconds * SAMPLE_RATE))


def confirmed(say, *answers):
    """Each answer, then "yes" when the robot asks "I heard ...: is that right?"."""
    return [a for answer in answers for a in (answer, say("yes"))]


class Transcript(Speaker):
    """The robot's side as text only (no WAV files: the measurements say a lot)."""

    def say(self, text):
        self.spoken.append(text)


class Person(QueueSource):
    """Answers the question with ``answer`` and every confirmation with ``confirm``
    ("yes" or "no"), then says nothing more (the question then times out)."""

    def __init__(self, robot, say, answer, confirm):
        super().__init__()
        self.robot, self.say, self.answer, self.confirm = robot, say, answer, confirm
        self.answered = False

    def listen(self, timeout_s):
        last = self.robot.spoken[-1] if self.robot.spoken else ""
        if last.startswith("I heard"):
            self.put(self.say(self.confirm))
        elif not self.answered:
            self.answered = True
            self.put(self.say(self.answer))
        else:
            self.put(None)
        return super().listen(timeout_s)


NUMBER_MEANINGS = {**NUMBERS, "repeat": REPEAT, "say again": REPEAT}


def menu_question(menu):
    """The question tests/voice_phrases.py names ``menu`` (None: a questionnaire item)."""
    if menu == "numbers":
        return None
    if menu == "skill":
        return skill_question()
    if menu == "all":
        return food_question(ALL_FOODS)
    return food_question(PLATES[menu], guess=GUESSES.get(menu))


def menu_meanings(vi, menu):
    question = menu_question(menu)
    return NUMBER_MEANINGS if question is None else vi.meanings(question)


def acted_on(vi, menu, timeout_s=30.0):
    """Ask the question of ``menu`` (the questionnaire for "numbers") and tell whether
    the robot took an answer (said "..., thank you.") before it timed out."""
    question = menu_question(menu)
    try:
        if question is None:
            vi.questionnaire("ours", timeout_s)
        else:
            vi.ask(question, timeout_s)
    except TimeoutError:
        pass
    return any(s.endswith(", thank you.") for s in vi.speaker.spoken)


# -- grammar and dictionary -------------------------------------------------------------
def test_grammar_is_exactly_the_phrases_and_valid_jsgf(recogniser):
    text = build_grammar(["Chicken", "cherry  tomato", "yes", "chicken"])
    assert text == (
        "#JSGF V1.0;\n\ngrammar answer;\n\npublic <answer> = chicken | cherry tomato | yes;\n"
    )
    fsg = recogniser.decoder.parse_jsgf(text)
    assert fsg.accept("cherry tomato") and fsg.accept("yes")
    assert not fsg.accept("cherry") and not fsg.accept("lettuce")
    for bad in ([], ["<chicken>"], ["chicken; public"], ["  "]):
        with pytest.raises(ValueError):
            build_grammar(bad)


def test_a_questions_grammar_is_its_choices_and_the_commands(robot, recogniser):
    vi, _ = voice(robot, recogniser, [])
    meanings = vi.meanings(food_question(PLATES["savory-salad"], guess="chicken"))
    assert meanings == {
        "chicken": "chicken",
        "chickens": "chicken",
        "lettuce": "lettuce",
        "cherry tomato": "cherry tomato",
        "cherry tomatoes": "cherry tomato",
        **COMMANDS,
    }
    assert set(vi.meanings(skill_question())) == {*SKILLS, "yes", "no", "repeat", "say again"}
    assert vi.intro(food_question(PLATES["savory-salad"], guess="chicken")).endswith(
        "You can say chicken, lettuce or cherry tomato, or yes if it is chicken."
    )
    # a guess that is not a choice is not offered as "yes"
    assert vi.intro(food_question(["rice"], guess="banana")).endswith("You can say rice.")


def test_every_food_skill_and_command_word_is_in_the_dictionary(recogniser):
    phrases = [*FOODS, *SKILLS, *COMMANDS, *NUMBERS]
    assert recogniser.missing(phrases) == []
    for word in {w for p in phrases for w in p.split()}:
        assert recogniser.pronunciations(word), word
    for word, variants in PRONUNCIATIONS.items():  # the added British variants
        assert set(variants) <= set(recogniser.pronunciations(word))
        assert len(recogniser.pronunciations(word)) >= 2
    assert recogniser.missing(["chicken zzqxv"]) == ["zzqxv"]
    with pytest.raises(ValueError, match="pronunciations"):
        recogniser.grammar(["zzqxv"])


# -- round trips through synthesized speech ------------------------------------------------
def test_every_food_and_skill_is_recognised_among_all_of_them(say, recogniser):
    """The hardest menu: all 15 foods (and their plurals) in one grammar."""
    vi = VoiceInterface(Speaker(), QueueSource(), recogniser=recogniser)
    food_meanings = vi.meanings(food_question(ALL_FOODS))
    skill_meanings = vi.meanings(skill_question())
    heard = {f: recogniser.recognise(say(f), list(food_meanings)) for f in FOODS}
    heard |= {s: recogniser.recognise(say(s), list(skill_meanings)) for s in SKILLS}
    meaning = {**food_meanings, **skill_meanings}
    wrong = {k: h for k, h in heard.items() if h is None or meaning[h] != k}
    print(f"\nrecognised {len(heard) - len(wrong)}/{len(heard)} foods and skills; wrong: {wrong}")
    assert wrong == {}
    assert len(heard) == len(FOODS) + len(SKILLS) == 18


@pytest.mark.parametrize("plate", sorted(PLATES))
def test_each_plate_menu_food_spoken_is_the_parsed_answer(plate, say, robot, recogniser):
    foods = PLATES[plate]
    vi, source = voice(robot, recogniser, confirmed(say, *(say(f) for f in foods)))
    for food in foods:
        q = food_question(foods)
        assert vi.ask(q, timeout_s=30.0) == {"food": food, "ranked": [[food, 100.0]]}
        assert robot.spoken[-2:] == [confirmation(food), f"{food}, thank you."]
    assert source.heard == 2 * len(foods)
    assert [normalise_food(h) for h in vi.heard[::2]] == list(foods)  # "green bean" too
    assert vi.heard[1::2] == ["yes"] * len(foods)
    assert (
        robot.spoken[0] == f"{PROMPTS['food']} You can say {', '.join(foods[:-1])} or {foods[-1]}."
    )
    # the robot really spoke: one WAV per sentence
    wavs = sorted((robot.out_dir).glob("*.wav"))
    assert len(wavs) == len(robot.spoken)
    with wave.open(str(wavs[0])) as w:
        assert w.getframerate() == 22050 and w.getnframes() > 22050  # more than a second


def test_skill_answer_keeps_the_context(say, robot, recogniser):
    vi, _ = voice(robot, recogniser, confirmed(say, say("scoop")))
    q = skill_question()
    assert vi.ask(q, 30.0) == {**q.context, "skill": "scoop", "ranked": []}
    assert robot.spoken[0].endswith("You can say skewer, scoop or twirl, or yes if it is skewer.")


def test_yes_takes_the_guess_no_and_repeat_listen_again(say, robot, recogniser):
    q = food_question(PLATES["thanksgiving"], guess="green beans")
    spoken = ["repeat", "no", "say again", "yes", "yes"]
    vi, _ = voice(robot, recogniser, [say(s) for s in spoken])
    assert vi.ask(q, 30.0)["food"] == "green beans"
    intro = vi.intro(q)
    assert robot.spoken == [
        intro,
        intro,
        "Which food is it, then?",
        intro,
        "I heard yes, green beans: is that right?",
        "green beans, thank you.",
    ]
    assert vi.heard == spoken


def test_questionnaire_by_voice(say, robot, recogniser):
    spoken = ["four", "two", "five", "one"]
    vi, _ = voice(robot, recogniser, confirmed(say, *(say(n) for n in spoken)))
    assert vi.questionnaire("ours", 30.0) == dict(zip(QUESTIONS, [4, 2, 5, 1], strict=True))
    assert [s for s in robot.spoken if s.endswith("thank you.")] == [
        f"{n}, thank you." for n in spoken
    ]
    assert [s for s in robot.spoken if s.startswith("I heard")] == [confirmation(n) for n in spoken]
    vi, _ = voice(robot, recogniser, confirmed(say, *[say("three")] * 4))
    assert set(vi.questionnaire("ours", 30.0).values()) == {3}


def test_every_number_is_recognised(say, recogniser):
    phrases = [*NUMBERS, "repeat", "say again"]
    assert {n: recogniser.recognise(say(n), phrases) for n in NUMBERS} == {n: n for n in NUMBERS}


def test_a_quiet_room_and_trailing_silence_as_rec_records_it(say, robot, recogniser):
    """sox's rec keeps 1.2 s of the room after the answer; a mic is never digital zero."""
    room = np.random.default_rng(3)
    pcm = np.frombuffer(say("cantaloupe"), dtype="<i2").astype(float)
    pcm = np.concatenate([pcm, np.zeros(int(1.2 * SAMPLE_RATE))])
    pcm = np.clip(pcm + room.normal(0, 30, pcm.size), -32768, 32767).astype("<i2").tobytes()
    vi, _ = voice(robot, recogniser, confirmed(say, pcm))
    assert vi.ask(food_question(PLATES["mixed-salad"]), 30.0)["food"] == "cantaloupe"


# -- the measurements: in-grammar answers, out-of-grammar speech --------------------------
def test_in_grammar_answers_are_accepted(say, recogniser):
    """The 77 in-grammar answers of tests/voice_phrases.py, each against its question's
    grammar, with the rejection on: at least 75 are heard as what was said (measured:
    77 with the default voice; 75 with en-gb, 77 with en-us at 140 and 220)."""
    vi = VoiceInterface(Transcript(), QueueSource(), recogniser=recogniser)
    wrong = []
    for said, menu, meaning in IN_GRAMMAR:
        meanings = menu_meanings(vi, menu)
        hearing = recogniser.hear(say(said), list(meanings))
        if hearing.accepted is None or meanings[hearing.accepted] != meaning:
            wrong.append((said, menu, hearing.accepted, hearing.why))
    right = len(IN_GRAMMAR) - len(wrong)
    print(f"\nin-grammar: {right}/{len(IN_GRAMMAR)} accepted as said; not: {wrong}")
    assert len(IN_GRAMMAR) == 77
    assert right >= 75


def test_out_of_grammar_speech_is_never_acted_on(say, recogniser):
    """The 40 out-of-grammar utterances of tests/voice_phrases.py, each said to its
    question by a person who answers "no" when the robot checks what it heard: at
    most 1 may be taken as an answer (measured: none, with each voice tried). Most are
    rejected outright (measured: 31, "Sorry, I did not catch that"); the rest are
    caught by the confirmation."""
    outright, denied, acted = [], [], []
    for said, menu in OUT_OF_GRAMMAR:
        robot = Transcript()
        person = Person(robot, say, said, confirm="no")
        vi = VoiceInterface(robot, person, recogniser=recogniser, clock=person.clock)
        if acted_on(vi, menu):
            acted.append((said, menu))
        asked = [s for s in robot.spoken if s.startswith("I heard")]
        (denied if asked else outright).append((said, menu, asked[:1]))
    print(
        f"\nout-of-grammar: {len(acted)}/{len(OUT_OF_GRAMMAR)} acted on {acted}; "
        f"{len(outright)} rejected outright, {len(denied)} denied at the confirmation: "
        f"{denied}"
    )
    assert len(OUT_OF_GRAMMAR) >= 20
    assert len(acted) <= 1
    assert len(outright) >= 25  # the confirmation is the second line, not the only one


def test_out_of_grammar_without_confirmation(say, recogniser):
    """What the rejection alone does (``confirm=False``): measured, 9 of the 40 are
    taken (honey as honeydew, hello there as lettuce, ten as two, ...), where the
    grammar alone heard 34 of the 40 as one of its phrases."""
    acted = []
    for said, menu in OUT_OF_GRAMMAR:
        robot = Transcript()
        person = Person(robot, say, said, confirm="no")
        vi = VoiceInterface(robot, person, recogniser=recogniser, clock=person.clock, confirm=False)
        if acted_on(vi, menu):
            acted.append(said)
    print(f"\nwithout confirmation: {len(acted)}/{len(OUT_OF_GRAMMAR)} acted on: {acted}")
    assert len(acted) <= 10


def test_why_speech_is_rejected(say, recogniser):
    vi = VoiceInterface(Transcript(), QueueSource(), recogniser=recogniser)
    salad = list(vi.meanings(food_question(PLATES["savory-salad"])))
    fruit = list(vi.meanings(food_question(PLATES["fruit"])))
    assert recogniser.hear(say("chicken"), salad).accepted == "chicken"
    # speech that only starts like a choice: "chicken", then "silence"
    nuggets = recogniser.hear(say("chicken nuggets"), salad)
    assert nuggets.phrase == "chicken" and nuggets.coverage < MIN_COVERAGE
    assert nuggets.accepted is None and "spans" in nuggets.why
    # a food that is not on the plate: the grammar's best is a command, but the food
    # not on the plate (a competitor) explains the speech better
    chicken = recogniser.hear(say("chicken"), fruit)
    assert chicken.phrase is not None and chicken.competitor == "chicken"
    assert chicken.accepted is None and "chicken" in chicken.why
    assert recogniser.hear(say("green"), ["green beans", *COMMANDS]).accepted is None
    assert recogniser.hear(noise(), salad).why == "no speech"
    # no competitor sounds like an allowed phrase; without competitors, none is searched
    assert "four" not in recogniser.competitors(["for", "yes"])
    assert "cherry" in recogniser.competitors(["cherry tomato"])
    assert recogniser.competitors(recogniser.vocabulary) == []
    assert set(default_vocabulary(VOCABULARY, recogniser.pronounce)) >= {
        *FOODS,
        *SKILLS,
        "green",
        "beans",
    }


# -- the confirmation -------------------------------------------------------------------
def test_confirmation_yes_accepts_no_asks_again(say, robot, recogniser):
    q = food_question(PLATES["savory-salad"])
    choices = "You can say chicken, lettuce or cherry tomato."
    vi, _ = voice(robot, recogniser, [say("chicken"), say("yes")])
    assert vi.ask(q, 30.0)["food"] == "chicken"
    assert robot.spoken[1:] == ["I heard chicken: is that right?", "chicken, thank you."]
    robot.spoken.clear()
    answers = ["chicken", "no", "lettuce", "say again", "lettuce", "yes"]
    vi, _ = voice(robot, recogniser, [say(a) for a in answers])
    assert vi.ask(q, 30.0)["food"] == "lettuce"
    assert robot.spoken[1:] == [
        "I heard chicken: is that right?",
        f"{MY_MISTAKE} {choices}",
        "I heard lettuce: is that right?",
        "I heard lettuce: is that right?",  # "say again" repeats the confirmation
        f"{SORRY} {YES_OR_NO}",  # "lettuce" is not an answer to it
        "lettuce, thank you.",
    ]
    assert vi.heard == ["chicken", "no", "lettuce", "say again", None, "yes"]
    # a timeout while confirming acts on nothing
    vi, _ = voice(robot, recogniser, [say("chicken"), None])
    with pytest.raises(TimeoutError):
        vi.ask(q, 30.0)
    assert robot.spoken[-1] == "I heard chicken: is that right?"


def test_confirm_false_takes_the_answer_at_once(say, robot, recogniser):
    vi, _ = voice(robot, recogniser, [say("rice")])
    vi.confirm = False
    assert vi.ask(food_question(PLATES["rice-bowl"]), 30.0)["food"] == "rice"
    assert robot.spoken[1:] == ["rice, thank you."]


def test_only_yes_confirms(say, recogniser):
    """The confirmation's grammar (yes, no, repeat, say again) against every
    out-of-grammar utterance and every food, skill and number said instead of yes or
    no: none is heard as "yes" (measured with each voice tried; at most 1 allowed)."""
    replies = sorted({s for s, _ in OUT_OF_GRAMMAR} | {*FOODS, *SKILLS, *NUMBERS})
    heard = {r: recogniser.recognise(say(r), list(COMMANDS)) for r in [*replies, "yes", "no"]}
    taken = [r for r in replies if heard[r] == "yes"]
    print(f"\nheard as yes: {len(taken)}/{len(replies)} {taken}")
    assert heard["yes"] == "yes" and heard["no"] == "no"
    assert len(taken) <= 1


# -- what is not an answer ----------------------------------------------------------------
def test_noise_and_silence_are_not_speech():
    assert prepare(noise()) is None and prepare(silence()) is None
    assert prepare(b"") is None and prepare(noise(seconds=0.05)) is None


def test_garbage_then_a_valid_answer_is_asked_again(say, robot, recogniser):
    q = food_question(PLATES["mixed-salad"])
    vi, source = voice(robot, recogniser, [noise(), silence(), say("honeydew"), say("yes")])
    assert vi.ask(q, 30.0)["food"] == "honeydew"
    sorry = f"{SORRY} {vi.choices(q)}"
    assert robot.spoken[1:] == [sorry, sorry, confirmation("honeydew"), "honeydew, thank you."]
    assert vi.heard == [None, None, "honeydew", "yes"] and source.heard == 4


def test_silence_until_the_timeout_raises_timeout_error(robot, recogniser):
    q = food_question(PLATES["pasta"])
    vi, source = voice(robot, recogniser, [silence(1.5)] * 10)
    with pytest.raises(TimeoutError):
        vi.ask(q, timeout_s=5.0)
    assert source.heard == 4  # 1.5 s each: the fourth ends past 5 s, no fifth listen
    assert robot.spoken.count(f"{SORRY} {vi.choices(q)}") == 4
    vi, _ = voice(robot, recogniser, [None])  # nobody spoke at all
    with pytest.raises(TimeoutError):
        vi.ask(q, timeout_s=5.0)


# -- pointing, status, errors --------------------------------------------------------------
class FakeTablet:
    """Answers the pointing questions with valid coordinates, records the rest."""

    def __init__(self):
        self.asked: list[str] = []
        self.statuses: list[tuple[str, str]] = []
        self.closed = False

    def ask(self, question, timeout_s):
        self.asked.append(question.kind)
        if question.kind == "box":
            return question.parse({"box": [10, 10, 80, 70]})
        w, h = question.size
        return question.parse({"points": [w * 0.25, h * 0.5, w * 0.75, h * 0.5]})

    def status(self, state, detail=""):
        self.statuses.append((state, detail))

    def questionnaire(self, method, timeout_s):
        raise AssertionError("the questionnaire is asked by voice")

    def close(self):
        self.closed = True


def test_a_recovery_episode_answered_by_voice(say, robot, recogniser):
    plate = generate_plate("savory-salad", 1)
    pipeline = BiteAcquisition(fake_backends(), fake_confidences())
    tablet = FakeTablet()
    assert isinstance(tablet, Interface)
    vi, source = voice(
        robot, recogniser, confirmed(say, say("lettuce"), say("twirl")), fallback=tablet
    )
    assert isinstance(vi, Interface)
    human = InterfaceHuman(vi)
    human.new_episode(1, PlateQuestions(plate.image, plate.foods))

    class Succeeds:
        def execute(self, action):
            return True

    loop = RecoveryLoop(
        pipeline.graph(),
        pipeline.policies(plate.image, np.random.default_rng(0)),
        make_selector("topo"),
        make_algorithm("query-for-all"),
        max_executions=3,
    )
    record = loop.run(plate.image, human, Succeeds())
    queries = [e for e in record.events if isinstance(e, QueryEvent)]
    assert [q.module for q in queries] == ["food_type", "bounding_box", "skill", "skill_parameters"]
    assert queries[0].answer == {"food": "lettuce", "ranked": [["lettuce", 100.0]]}
    assert queries[0].previous_output["food"] == "chicken"  # the robot's own label
    assert queries[1].answer["food"] == "lettuce"  # the box is for the spoken food
    assert queries[2].answer["skill"] == "twirl"
    assert tablet.asked == ["box", "points"] and source.heard == 4
    assert robot.spoken.count(ON_TABLET) == 2
    assert "lettuce, thank you." in robot.spoken and "twirl, thank you." in robot.spoken
    assert ("thinking", "Thank you! Let me think.") in tablet.statuses  # forwarded, not spoken
    assert "Thank you! Let me think." not in robot.spoken
    vi.close()
    assert tablet.closed


def test_pointing_without_a_fallback_is_a_clear_error(robot, recogniser):
    plate = generate_plate("savory-salad", 1)
    vi, _ = voice(robot, recogniser, [])
    q = Question(
        "b1-q2", "box", "bounding_box", "Tap", ("chicken",), "chicken", None, image=plate.image
    )
    with pytest.raises(RuntimeError, match=r"needs pointing.*fallback"):
        vi.ask(q, 10.0)
    assert robot.spoken == []


def test_status_speaks_only_what_is_worth_hearing(robot, recogniser):
    tablet = FakeTablet()
    vi, _ = voice(robot, recogniser, [None], fallback=tablet)
    vi.status("thinking", "Let me look at the plate.")
    vi.status("executing", "Picking up chicken...")
    assert robot.spoken == []
    vi.status("failed", "That did not work. Let me think again.")
    assert robot.spoken == ["That did not work, let me try again."]
    with pytest.raises(TimeoutError):
        vi.ask(food_question(["rice"]), 5.0)
    vi.status("thinking", "No answer in time: I will try on my own.")  # after a timeout: heard
    vi.status("thinking", "Let me look at the plate.")
    assert robot.spoken[-1] == "No answer in time: I will try on my own."
    assert len(tablet.statuses) == 5


def test_missing_espeak_ng_is_a_clear_error(tmp_path):
    with pytest.raises(VoiceUnavailable) as e:
        Speaker(executable=str(tmp_path / "no-espeak-ng"))
    assert "pip install 'modularhil[voice]'" in str(e.value)
    assert "apt-get install espeak-ng sox" in str(e.value) and INSTALL_HINT in str(e.value)
    with pytest.raises(VoiceUnavailable, match="rec"):
        MicrophoneSource(executable=str(tmp_path / "no-rec"))


def test_missing_pocketsphinx_is_a_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "pocketsphinx", None)  # import fails
    with pytest.raises(VoiceUnavailable, match=r"pip install 'modularhil\[voice\]'"):
        Recogniser()


# -- the microphone, with a stand-in for rec -----------------------------------------------
def fake_rec(path, script):
    path.write_text("#!/bin/sh\n" + script)
    path.chmod(path.stat().st_mode | stat.S_IEXEC)
    return str(path)


def test_microphone_source_reads_one_utterance_or_times_out(tmp_path, say):
    raw = tmp_path / "utt.raw"
    raw.write_bytes(say("rice"))
    mic = MicrophoneSource(executable=fake_rec(tmp_path / "rec", f"sleep 0.2; cat {raw}\n"))
    cmd = mic.command()
    assert cmd[1:] == [
        *("-q", "-t", "raw", "-r", "16000", "-c", "1", "-b", "16", "-e", "signed-integer", "-L"),
        *("-", "silence", "1", "0.1", "1%", "1", "1.2", "1%", "trim", "0", "8"),
    ]
    assert mic.listen(5.0) == raw.read_bytes()
    quiet = MicrophoneSource(executable=fake_rec(tmp_path / "rec2", "sleep 30\n"))
    assert quiet.listen(0.3) is None  # nothing written: nobody spoke
    broken = MicrophoneSource(
        executable=fake_rec(tmp_path / "rec3", "echo no device >&2; exit 2\n")
    )
    with pytest.raises(RuntimeError, match="no device"):
        broken.listen(5.0)


def test_queue_source_without_timeout_and_nothing_left_is_eof():
    with pytest.raises(EOFError):
        QueueSource().listen(None)


def test_grammars_are_reused_and_bounded(say, recogniser, monkeypatch):
    import modularhil.interfaces.voice as voice_module

    monkeypatch.setattr(voice_module, "MAX_GRAMMARS", 2)
    r = Recogniser(words=VOCABULARY)
    menus = [["rice", "grape"], ["rice", "banana"], ["rice", "meatball"], ["rice", "grape"]]
    assert [r.recognise(say("rice"), m) for m in menus] == ["rice"] * 4
    assert len(r._searches) == 2  # the first menu was dropped, then built again
    assert r.recognise(say("rice"), ["rice", "meatball"]) == "rice"
