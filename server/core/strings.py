"""The translation table: every participant-facing string that is not one of the study's texts.

Buttons, rating labels, status lines, notices, errors, the join and message pages: each is a key
here, and nowhere else (``tests/server/core/test_strings.py`` fails on a participant-
facing string written in the page, its script or the page routes). A study picks a ``language``
(its ``<html lang>``) and may override any string in its ``[strings]`` table; English ships, and a
string a language does not have falls back to English.

The rating labels' strings (``label.*``) are those the conditions' registry names
(:mod:`study.conditions`: each label's text and, for the stars, spoken name); a study that names a
condition whose strings are missing here is refused (:func:`missing_condition_keys`).

Placeholders in braces (``{iteration}``) are filled in by whoever shows the string: the page's
script (``t(key, values)``) or the server (:func:`fill`).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

EN: dict[str, str] = {
    # The page frame
    "page.title": "Study",
    "page.skip": "Skip to content",
    "page.loading": "Loading…",
    "page.noscript": "This study needs JavaScript turned on.",
    "notice.offline": "Connection lost. Reconnecting… Your answers are kept.",
    "error.heading": "Something went wrong",
    "error.bad_link": "This study link is not valid. Please use the link you were given.",
    "error.unknown_step": "This page cannot show the study's next step. Please reload the page.",
    "error.generic": "The study could not go on. Please reload the page; if that does not help, "
                     "contact the researchers.",
    # Consent
    "consent.heading": "Information and consent",
    "consent.checkbox": "I have read the information above and I agree to take part.",
    "consent.agree": "I agree, start the study",
    "consent.decline": "I do not want to take part",
    # Instructions, rating, break
    "instructions.heading": "How it works",
    "instructions.start": "Start",
    "progress.part_throw": "Part {part} of {parts} · Throw {iteration} of {max}",
    "progress.throw": "Throw {iteration} of {max}",
    "rating.heading": "Watch the robot's throw and rate it",
    "rating.viewer_title": "3D view of the robot's throw",
    "robot.about_to_throw": "The robot is about to throw. Please watch it.",
    "robot.paused": "The robot is paused. Please wait: the experimenter will start it again.",
    "robot.thrown": "The robot has thrown.",
    "robot.status_paused": "The robot is paused…",
    "robot.status_watch": "Watch the robot…",
    "rating.loading": "Loading the throw…",
    "rating.loading_again": "Loading the throw again…",
    "rating.replaying": "Replaying…",
    "rating.question": "How was this throw?",
    "rating.watch": "Watch the throw…",
    "rating.rate": "Rate this throw.",
    "rating.wait": "Please wait…",
    "rating.sending": "Sending your rating…",
    "rating.thanks": "Thanks! The robot is getting ready…",
    "rating.replay": "Replay",
    "rating.target": "Target: {distance} m from the robot",
    "rating.button_name": "{name} (key {key})",
    "inset.caption": "From above",
    "inset.label": "The landing seen from above: the round target and a cross where the ball "
                   "came down",
    "label.1": "★",
    "label.2": "★★",
    "label.3": "★★★",
    "label.4": "★★★★",
    "label.5": "★★★★★",
    "label.too_short": "Too short",
    "label.short": "Short",
    "label.hit": "Hit",
    "label.long": "Long",
    "label.too_long": "Too long",
    "label.stars_one": "1 star",
    "label.stars_many": "{n} stars",
    "break.heading": "Part one is done",
    "break.start": "Start part two",
    # Questionnaire
    "questionnaire.heading": "A few last questions",
    "questionnaire.intro_optional": "These questions are optional. Answer any you like, or skip "
                                    "them.",
    "questionnaire.intro_required": "Questions marked as required need an answer; the others "
                                    "are optional.",
    "questionnaire.required": "(required)",
    "questionnaire.submit": "Send answers",
    "questionnaire.skip": "Skip",
    "questionnaire.invalid": "Please check your answers: {problem}",
    # The end
    "done.heading": "The end of the study",
    "done.code_intro": "Your completion code is:",
    "done.copy": "Copy",
    "done.copied": "Copied",
    "done.selected": "Selected: press Ctrl+C",
    "done.code_hint": "Enter this code on the platform you came from. You can close this page.",
    "done.close": "You can close this page now.",
    "done.redirect": "In a few seconds you are taken back to the platform with your code.",
    "done.continue": "Continue to the platform now",
    "declined.heading": "Not taking part",
    "declined.return": "Back to the platform",
    # The join link and the message pages (server-rendered)
    "join.opening": "Opening the study…",
    "join.continue": "Continue to the study",
    "message.home_title": "ThrowLab",
    "message.home_text": "Open the study link you were given to take part.",
    "message.cannot_join": "Cannot join the study",
    "message.unknown_study": "This study link is not known. Please check that you copied the "
                             "whole link you were given.",
    "message.closed": "This study is closed and takes no new participants. Thank you for your "
                      "interest.",
    "message.link_invalid": "Link not valid",
    "message.unknown_participant": "This participant link is not known. Please use the link you "
                                   "were given, or join again from the study link.",
    "message.return": "Return to the platform",
}

TABLE: dict[str, dict[str, str]] = {"en": EN}
"""Strings by language; ``EN`` has every key."""


def missing_condition_keys(names: Iterable[str]) -> list[str]:
    """The strings the rating conditions ``names`` need (their labels' texts and spoken names,
    :mod:`study.conditions`) that the table does not have."""
    from study.conditions import condition

    needed = {key for name in names for spec in [condition(name)]
              for key in (*spec.text_keys.values(), *spec.spoken_keys.values())}
    return sorted(needed - set(EN))


def unknown_keys(overrides: Mapping[str, str]) -> list[str]:
    """The keys of ``overrides`` (a study's ``[strings]``) the table does not have."""
    return sorted(set(overrides) - set(EN))


def strings_for(language: str, overrides: Mapping[str, str] | None = None) -> dict[str, str]:
    """Every string for ``language`` (English where it has none), with a study's overrides."""
    base = TABLE.get(language) or TABLE.get(language.split("-")[0], {})
    return {**EN, **base, **(overrides or {})}


def fill(template: str, **values: object) -> str:
    """``template`` with its ``{name}`` placeholders filled in (unknown ones stay)."""
    for name, value in values.items():
        template = template.replace("{" + name + "}", str(value))
    return template
