"""The exclusive-input and stamp rules (loop.inputs), without ROS."""

from __future__ import annotations

from pendulum_ros.loop.inputs import LOOKUP_PERIOD, ExclusiveInput, Publisher, SampleStamps, full_node_name

SUP = Publisher("/supervisor", b"s" * 16)
ROGUE = Publisher("/rogue", b"r" * 16)
SUP2 = Publisher("/supervisor", b"t" * 16)


def graph(*pubs):
    calls = []

    def publishers():
        calls.append(1)
        return list(pubs)

    return publishers, calls


def test_full_node_names() -> None:
    assert full_node_name("/", "supervisor") == "/supervisor"
    assert full_node_name("/rig_a", "supervisor") == "/rig_a/supervisor"
    assert full_node_name("/", "") == ""


def test_the_sole_expected_publisher_is_used_and_the_graph_asked_once() -> None:
    inp = ExclusiveInput("/command_stamped", "/supervisor")
    pubs, calls = graph(SUP)
    assert all(inp.message(1, pubs, t) for t in range(100))
    assert len(calls) == 1 and inp.violation == "" and inp.unused == 0 and inp.publisher == SUP


def test_a_second_publisher_is_a_violation_naming_both_and_no_message_is_used_while_it_is_there() -> None:
    inp = ExclusiveInput("/command_stamped", "/supervisor")
    assert inp.message(1, graph(SUP)[0], 0.0)
    pubs, calls = graph(SUP, ROGUE)
    used = [inp.message(2, pubs, 1.0 + i * LOOKUP_PERIOD / 4) for i in range(37)]  # asked every LOOKUP_PERIOD
    assert not any(used) and inp.unused == 37 and len(calls) == 10
    assert inp.violation == "2 publishers on /command_stamped: /rogue, /supervisor (only /supervisor may publish)"
    # the rogue left: the supervisor's messages are used again (the caller's e-stop / FAULT stays
    # latched until the operator's reset), and the reason stays until reset
    assert inp.message(1, graph(SUP)[0], 50.0) and inp.violation
    inp.reset()
    assert inp.violation == "" and inp.message(1, graph(SUP)[0], 51.0)


def test_a_new_publisher_is_judged_at_a_tick_before_any_message() -> None:
    inp = ExclusiveInput("/command_stamped", "/supervisor")
    assert inp.message(1, graph(SUP)[0], 0.0)
    assert inp.poll(2, graph(SUP, ROGUE)[0], 0.1).startswith("2 publishers")
    # the supervisor died and a rogue came alone: the count went 1 -> 0 -> 1 between two ticks,
    # unseen; but a tick that saw the 0 has the graph asked again at the 1
    other = ExclusiveInput("/command_stamped", "/supervisor")
    assert other.message(1, graph(SUP)[0], 0.0)
    assert other.poll(0, graph()[0], 0.1) == ""
    assert not other.message(1, graph(ROGUE)[0], 0.2)
    assert other.violation == "foreign publisher on /command_stamped: /rogue (only /supervisor may publish)"


def test_a_writer_dds_matched_before_the_graph_names_it_is_a_second_publisher() -> None:
    inp = ExclusiveInput("/joint_states")
    assert not inp.message(2, graph(Publisher("/driver", b"d"))[0], 0.0)
    assert inp.violation == (
        "2 publishers on /joint_states: (a node the graph does not name yet), /driver (only one may publish)"
    )


def test_a_second_graph_in_the_same_namespace_is_named_as_such() -> None:
    inp = ExclusiveInput("/command_stamped", "/supervisor")
    assert inp.check([SUP, SUP2]).startswith("a second graph in the same namespace: 2 nodes named /supervisor")
    plain = ExclusiveInput("/joint_states")  # any one publisher: the supervisor's inputs
    assert plain.check([Publisher("/driver", b"a"), Publisher("/driver", b"b")]).startswith("a second graph")
    fresh = ExclusiveInput("/joint_states")
    assert fresh.check([Publisher("/driver", b"a")]) == "" and fresh.verified


def test_a_publisher_the_graph_does_not_name_yet_is_neither_used_nor_a_violation() -> None:
    inp = ExclusiveInput("/command_stamped", "/supervisor")
    pubs, calls = graph(Publisher("", SUP.gid))
    assert not inp.message(1, pubs, 0.0)
    assert not inp.message(1, pubs, 0.5 * LOOKUP_PERIOD)  # not asked again so soon
    assert len(calls) == 1 and inp.violation == "" and inp.unused == 2
    assert inp.message(1, graph(SUP)[0], 2 * LOOKUP_PERIOD)  # named now


def test_no_publisher_is_no_violation_and_a_restarted_commander_is_verified_again() -> None:
    inp = ExclusiveInput("/command_stamped", "/supervisor")
    assert inp.poll(0, graph()[0], 0.0) == ""
    assert inp.message(1, graph(SUP)[0], 0.1)
    inp.poll(0, graph()[0], 0.2)  # it stopped
    assert inp.message(1, graph(SUP2)[0], 0.3) and inp.publisher == SUP2


def test_stamps_must_advance_on_the_sample_grid() -> None:
    dt = 1_000_000  # 1 ms
    st = SampleStamps(dt)
    assert st.take(0) and st.take(dt) and st.take(5 * dt)  # a gap of lost samples is fine
    # the probe's spoofs (1e6 s, 5 s, -100 s, 2**31 - 1 s) among the driver's own samples
    spoofs = [10**6 * 10**9, 5 * 10**9, -100 * 10**9, (2**31 - 1) * 10**9]
    refused = [5 * dt, 4 * dt, 5 * dt + dt // 2, 106 * dt, *spoofs]
    assert not any(st.take(s) for s in refused)
    assert st.refused == len(refused) and st.last == 5
    assert st.take(6 * dt + 3)  # within 0.1 % of the grid (a rounded float stamp)
    assert [st.take(k * dt) for k in range(7, 12)] == [True] * 5


def test_a_far_jump_is_followed_only_when_the_publisher_goes_on_from_it() -> None:
    dt = 5_000_000
    st = SampleStamps(dt, max_gap=1000)
    assert st.take(0) and st.take(dt)
    assert not st.take(5000 * dt)  # a reader frozen for 25 s catches up: the first far sample refused
    assert st.take(5001 * dt) and st.take(5002 * dt) and st.last == 5002  # then followed
    assert not st.take(10**6 * dt) and st.take(5003 * dt)  # a lone far stamp: never followed
    assert not st.take(5003 * dt)


def test_a_first_stamp_far_from_zero_is_followed_only_from_its_continuation() -> None:
    dt = 1_000_000
    fresh = SampleStamps(dt)
    assert not fresh.take(10**6 * 10**9) and not fresh.take(-dt)  # lone spoofs before any sample
    assert fresh.take(3 * dt) and not fresh.take(0)
    late = SampleStamps(dt)  # a supervisor started beside a driver running for a day
    day = 86_400_000
    assert not late.take(day * dt) and late.take((day + 1) * dt)
    late.restart()
    assert late.take(0)
