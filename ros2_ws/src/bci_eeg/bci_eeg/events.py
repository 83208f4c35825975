"""The action onsets a recording marks: "correct" / "error" annotations, or the codes a lab's
acquisition writes for them (plain Python, so that the launcher checks --eeg-event without MNE)."""

EVENT_ID = {"correct": 1, "error": 2}   # annotation texts of action onsets and their class codes


def parse_events(specs) -> dict:
    """["correct=1", "error=2", "error=Stimulus/S  3"] -> {"correct": [1], "error": [2, "Stimulus/S  3"]}:
    the codes a lab's acquisition marks the two kinds of action onset with, each a trigger value
    on the stim channel (digits) or the text of an annotation (BrainVision markers, EDF+)."""
    events = {label: [] for label in EVENT_ID}
    for spec in specs:
        label, sep, code = spec.partition("=")
        if not sep or label not in EVENT_ID or not code:
            raise ValueError(f"event {spec!r}: give correct=CODE or error=CODE, CODE a trigger value or an "
                             "annotation's text")
        events[label].append(int(code) if code.isdigit() else code)
    if not all(events.values()):
        raise ValueError(f"events {list(specs)}: need codes for both {' and '.join(EVENT_ID)}")
    both = set(events["correct"]) & set(events["error"])
    if both:
        raise ValueError(f"events {list(specs)}: {sorted(map(str, both))} both correct and error")
    return events
