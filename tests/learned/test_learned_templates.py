"""LID serialisation: goals and histories as English (no torch needed)."""

from __future__ import annotations

import pytest

from learned.templates import (
    GoalPredicate,
    PastAction,
    action_sentence,
    goal_text,
    history_text,
    parse_action,
    parse_goal,
    plural,
    predicate_sentence,
    template_sentences,
)
from symplan.errors import InputError


def test_goal_examples_from_the_paper():
    assert goal_text("INSIDE(plate, dishwasher):2; CLOSE(dishwasher); TURNON(dishwasher)") == (
        "put two plates inside the dishwasher, close the dishwasher, turn on the dishwasher.")
    assert goal_text("ON(cutleryfork, kitchentable):3") == (
        "put three cutleryforks on the kitchentable.")
    assert goal_text("INSIDE(waterglass, sink)") == "put one waterglass inside the sink."
    assert goal_text("INSIDE(chicken, microwave):1; TURNON(stove)") == (
        "put one chicken inside the microwave, turn on the stove.")


def test_parse_goal_keeps_order_and_counts():
    goal = parse_goal(" INSIDE( plate , dishwasher ):2 ;CLOSE(dishwasher);")
    assert goal == [GoalPredicate("INSIDE", ("plate", "dishwasher"), 2),
                    GoalPredicate("CLOSE", ("dishwasher",), 1)]
    assert str(goal[0]) == "INSIDE(plate, dishwasher):2"


@pytest.mark.parametrize("text, column", [("INSIDE(plate dishwasher", 1), ("", 1),
                                          ("CLOSE(dishwasher); TURNON()", 19),
                                          ("ON(plate, sink):0", 1)])
def test_bad_goals_name_the_position(text, column):
    with pytest.raises(InputError) as err:
        parse_goal(text, "goal.txt")
    assert err.value.file == "goal.txt" and err.value.column == column


def test_plurals():
    assert [plural(w) for w in ("plate", "waterglass", "wineglass", "cutleryfork", "candy",
                                "box", "toy")] == ["plates", "waterglasses", "wineglasses",
                                                   "cutleryforks", "candies", "boxes", "toys"]


def test_history_sentences():
    actions = ("(walk kitchen)", "(grab plate_3)", "(open dishwasher_1)",
               "(putin plate_3 dishwasher_1)", "(close dishwasher_1)", "(switchon dishwasher_1)",
               "(putback milk_2 kitchentable_1)", "(walk bedroom_2)")
    history = [parse_action(a) for a in actions]
    assert [action_sentence(a) for a in history] == [
        "I have walked to the kitchen", "I have grabbed one plate", "I have opened the dishwasher",
        "I have put one plate inside the dishwasher", "I have closed the dishwasher",
        "I have turned on the dishwasher", "I have put one milk on the kitchentable",
        "I have walked to the bedroom"]
    assert history_text(history[2:4]) == (
        "I have opened the dishwasher, I have put one plate inside the dishwasher.")
    assert history_text(history, window=1) == "I have walked to the bedroom."
    assert history_text(history, window=0) == "" and history_text([]) == ""


def test_unknown_predicates_and_verbs_still_render():
    assert predicate_sentence(GoalPredicate("FACING", ("tv", "sofa"))) == (
        "make one tv facing the sofa")
    assert action_sentence(PastAction("wipe", ("table",))) == "I have done wipe the table"


def test_template_vocabulary_covers_novel_goals():
    words = {w for s in template_sentences(["plate", "milk", "fridge", "dishwasher"])
             for w in s.split()}
    novel = goal_text("INSIDE(milk, dishwasher):2; INSIDE(plate, fridge):3")
    assert set(novel.replace(",", "").replace(".", "").split()) <= words


def test_word_tokenizer_shares_the_singular_token_with_its_plural():
    pytest.importorskip("tokenizers")
    from learned.backbones import word_tokenizer

    tok = word_tokenizer(["plate", "waterglass", "dishwasher", "sink"])
    text = goal_text("INSIDE(plate, dishwasher):2; INSIDE(waterglass, sink):3")
    tokens = tok.tokenize(text)
    assert tokens[:5] == ["put", "two", "plate", "##s", "inside"]
    assert ["waterglass", "##es"] == tokens[tokens.index("three") + 1:][:2]
    assert tok.unk_token not in tokens
    history = history_text([PastAction("putin", ("plate", "dishwasher"))])
    assert tok.unk_token not in tok.tokenize(history)
    # one id per stem: the goal's "plates" and the node "plate" meet in the embedding table
    assert tok("plates")["input_ids"][0] == tok("plate")["input_ids"][0]
