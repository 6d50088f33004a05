"""The voice interface with the real espeak-ng and pocketsphinx: the person's answers
are synthesized speech (espeak-ng's en-us voice at its default speed), converted to
16 kHz with sox, and recognised by the grammar of each question."""

from __future__ import annotations

import stat
import sys
import wave

import numpy as np
import pytest
from feeding_fakes import fake_backends, fake_confidences

from modularhil.events import QueryEvent
from modularhil.feeding.foods import FOODS, PLATES, SKILLS
from modularhil.feeding.pipeline import BiteAcquisition
from modularhil.feeding.plate import generate_plate
from modularhil.interfaces import Interface, InterfaceHuman, Question
from modularhil.interfaces.questionnaire import QUESTIONS
from modularhil.interfaces.questions import PROMPTS, normalise_food
from modularhil.interfaces.voice import (
    COMMANDS,
    INSTALL_HINT,
    NUMBERS,
    ON_TABLET,
    PRONUNCIATIONS,
    SAMPLE_RATE,
    SORRY,
    MicrophoneSource,
    QueueSource,
    Recogniser,
    Speaker,
    VoiceInterface,
    VoiceUnavailable,
    build_grammar,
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
    return Recogniser()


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
        "b1-q1", "food", "food_type", PROMPTS["food"], tuple(choices), guess, {"food": guess}
    )


def skill_question(guess="skewer"):
    ctx = {"food": "rice", "box": [1.0, 2.0, 30.0, 40.0], "score": 1.0}
    return Question(
        "b1-q3", "skill", "skill", PROMPTS["skill"], SKILLS, "rice", {"skill": guess}, context=ctx
    )


def noise(seconds=1.5, rms=3000.0, seed=1):
    x = np.random.default_rng(seed).normal(0.0, rms, int(seconds * SAMPLE_RATE))
    return np.clip(x, -32768, 32767).astype("<i2").tobytes()


def silence(seconds=1.5):
    return bytes(2 * int(seconds * SAMPLE_RATE))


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
    with pytest.raises(ValueError, match="PRONUNCIATIONS"):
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
    vi, source = voice(robot, recogniser, [say(f) for f in foods])
    for food in foods:
        q = food_question(foods)
        assert vi.ask(q, timeout_s=30.0) == {"food": food, "ranked": [[food, 100.0]]}
        assert robot.spoken[-1] == f"{food}, thank you."
    assert source.heard == len(foods)
    assert [normalise_food(h) for h in vi.heard] == list(foods)  # "green bean" means it too
    assert (
        robot.spoken[0] == f"{PROMPTS['food']} You can say {', '.join(foods[:-1])} or {foods[-1]}."
    )
    # the robot really spoke: one WAV per sentence
    wavs = sorted((robot.out_dir).glob("*.wav"))
    assert len(wavs) == len(robot.spoken)
    with wave.open(str(wavs[0])) as w:
        assert w.getframerate() == 22050 and w.getnframes() > 22050  # more than a second


def test_skill_answer_keeps_the_context(say, robot, recogniser):
    vi, _ = voice(robot, recogniser, [say("scoop")])
    q = skill_question()
    assert vi.ask(q, 30.0) == {**q.context, "skill": "scoop", "ranked": []}
    assert robot.spoken[0].endswith("You can say skewer, scoop or twirl, or yes if it is skewer.")


def test_yes_takes_the_guess_no_and_repeat_listen_again(say, robot, recogniser):
    q = food_question(PLATES["thanksgiving"], guess="green beans")
    vi, _ = voice(robot, recogniser, [say("repeat"), say("no"), say("say again"), say("yes")])
    assert vi.ask(q, 30.0)["food"] == "green beans"
    intro = vi.intro(q)
    assert robot.spoken == [
        intro,
        intro,
        "Which food is it, then?",
        intro,
        "green beans, thank you.",
    ]
    assert vi.heard == ["repeat", "no", "say again", "yes"]


def test_questionnaire_by_voice(say, robot, recogniser):
    spoken = ["four", "two", "five", "one"]
    vi, _ = voice(robot, recogniser, [say(n) for n in spoken])
    assert vi.questionnaire("ours", 30.0) == dict(zip(QUESTIONS, [4, 2, 5, 1], strict=True))
    assert [s for s in robot.spoken if s.endswith("thank you.")] == [
        f"{n}, thank you." for n in spoken
    ]
    vi, _ = voice(robot, recogniser, [say("three")] * 4)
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
    vi, _ = voice(robot, recogniser, [pcm])
    assert vi.ask(food_question(PLATES["mixed-salad"]), 30.0)["food"] == "cantaloupe"


# -- what is not an answer ----------------------------------------------------------------
def test_noise_and_silence_are_not_speech():
    assert prepare(noise()) is None and prepare(silence()) is None
    assert prepare(b"") is None and prepare(noise(seconds=0.05)) is None


def test_garbage_then_a_valid_answer_is_asked_again(say, robot, recogniser):
    vi, source = voice(robot, recogniser, [noise(), silence(), say("honeydew")])
    assert vi.ask(food_question(PLATES["mixed-salad"]), 30.0)["food"] == "honeydew"
    assert robot.spoken[1:] == [SORRY, SORRY, "honeydew, thank you."]
    assert vi.heard == [None, None, "honeydew"] and source.heard == 3


def test_silence_until_the_timeout_raises_timeout_error(robot, recogniser):
    vi, source = voice(robot, recogniser, [silence(1.5)] * 10)
    with pytest.raises(TimeoutError):
        vi.ask(food_question(PLATES["pasta"]), timeout_s=5.0)
    assert source.heard == 4  # 1.5 s each: the fourth ends past 5 s, no fifth listen
    assert robot.spoken.count(SORRY) == 4
    vi, _ = voice(robot, recogniser, [None])  # nobody spoke at all
    with pytest.raises(TimeoutError):
        vi.ask(food_question(PLATES["pasta"]), timeout_s=5.0)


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
    vi, source = voice(robot, recogniser, [say("lettuce"), say("twirl")], fallback=tablet)
    assert isinstance(vi, Interface)
    human = InterfaceHuman(vi)
    human.new_bite(1, plate.image, plate.foods)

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
    assert tablet.asked == ["box", "points"] and source.heard == 2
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
    r = Recogniser()
    menus = [["rice", "grape"], ["rice", "banana"], ["rice", "meatball"], ["rice", "grape"]]
    assert [r.recognise(say("rice"), m) for m in menus] == ["rice"] * 4
    assert len(r._searches) == 2  # the first menu was dropped, then built again
    assert r.recognise(say("rice"), ["rice", "meatball"]) == "rice"
