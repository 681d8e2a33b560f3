"""The attack table above the model: one row per kind, read by the drill, the planners, the
scene, the figures and the study."""


from groundstation import attack_kinds as ak
from groundstation.model.attacks import ATTACKS, TargetShape
from groundstation.model.faults import Faults
from groundstation.protocol.vocab import AdversaryAction, AlertKind
from sim_vehicles import cli as sim_cli


def test_the_two_tables_list_the_same_kinds_in_the_same_order():
    assert list(ak.PLAYS) == list(ATTACKS)
    assert ak.KINDS == tuple(str(k) for k in ATTACKS)


def test_each_action_and_each_alert_belongs_to_one_kind():
    actions = [p.action for p in ak.PLAYS.values()]
    alerts = [p.alert for p in ak.PLAYS.values()]
    assert len(set(actions)) == len(actions) and len(set(alerts)) == len(alerts)
    for p in ak.PLAYS.values():
        assert ak.by_action(p.action) is p and ak.by_action(str(p.action)) is p
        assert ak.by_alert(p.alert) is p and ak.by_alert(str(p.alert)) is p
    assert set(actions) == set(AdversaryAction) and set(alerts) == set(AlertKind)
    assert ak.by_action("teleport") is None and ak.by_alert("alien") is None


def test_every_adversary_is_a_sim_vehicles_subcommand_with_its_flags(capsys):
    for p in ak.PLAYS.values():
        assert sim_cli.SUBCOMMANDS[p.adversary] == f"sim_vehicles.adversary.{p.adversary}"
        try:
            code = sim_cli.main([p.adversary, "--help"])
        except SystemExit as done:  # argparse's --help exits
            code = done.code
        assert code == 0
        usage = capsys.readouterr().out
        for flag in (*p.adversary_flags[::2], p.target_flag, p.strategy_flag):
            if flag is not None:
                assert flag in usage, f"{p.adversary} --help lacks {flag}"


def test_effect_of_names_targets_by_index_and_ignores_a_misshapen_one():
    assert ak.effect_of("jam", [4, 1]) == Faults(cut_links=[(1, 4)])
    assert ak.effect_of("dos", [3]) == Faults(removed=[3])
    assert ak.effect_of("gps", [0]) == Faults(frozen=[0])
    assert ak.effect_of("jam", [1]) == Faults() and ak.effect_of("dos", [1, 2]) == Faults()
    assert ak.effect_of("jam", [2, 2]) == Faults()
    assert ak.effects([("gps", [0]), ("jam", [1, 2]), ("dos", [2])]) == Faults([0], [], [2])


def test_a_link_kind_has_no_vehicle_mark_in_use_and_each_vehicle_kind_has_its_own():
    marks = [p.mark for p in ak.PLAYS.values() if p.target is TargetShape.VEHICLE]
    assert len(set(marks)) == len(marks) and all(m.isupper() for m in marks)
    assert len({p.colour for p in ak.PLAYS.values()}) == len(ak.PLAYS)
