"""The behaviour lock: fixed trials give, to the bit, the decisions and the controls they gave when this test was
written (issue #17: the package moved into wings, and nothing it computes may change with the move); on another
CPU family, to the last bits of DESPOT's bounds (see :data:`BOUND_RTOL`).

Per case, one short in-process lockstep trial (the engine of ``cpod run --in-process``, ``RunLog`` included):
- every ego decision of the planner modes' T-junction and single-lane trials, under both ``[planner] occlusion``
  models: the tick, ``a_acc``, ``a_cpod``, DESPOT's root lower and upper bounds (``repr``, so exact) and its
  trial count;
- a digest of the trial's controls (every control applied, every tick, to 9 significant digits, hashed). The
  exact controls differ in their last bits between CPU families: on an AVX2-only AMD EPYC, 6 of the 7 exact
  digests changed while every decision agreed with the literals to an ulp; the rounded digests were captured
  there, at 0fd9233.

The literals were captured on main at 1a2ccf0 with ``python -m tests.test_behaviour_lock``, which prints them.
A change of the planner's model that is meant to change its decisions updates them on purpose; a refactoring
never does. On purpose so far: the single lane's hypotheses case, when issue 14 gave that scenario its own prior
of unseen traffic and planning switch rate (``scenarios/single_lane.toml``).
"""

import dataclasses

import pytest

from cpod_common.world import scenarios
from cpod_common.runner.launcher import RunLog
from cpod_common.runner.service_agents import make_agents
from cpod_common.runner.simulation import Simulation

SECONDS = 14.0  # each trial stops here (28 decisions at 2 Hz)
SEED = 4
CONTROL_DIGITS = 9  # the controls' digest holds to 9 significant digits: exact controls differ in ulps by CPU


def trial(scenario_name: str, mode: str, occlusion: str, seconds: float = SECONDS, seed: int = SEED):
    """(controls_digest, per decision (tick, a_acc, a_cpod, repr(lower), repr(upper), trials))."""
    sc = scenarios.load(scenario_name)
    sc = dataclasses.replace(sc, sim=dataclasses.replace(sc.sim, max_time=seconds),
                             planner={**sc.planner, "occlusion": occlusion})
    drawn = sc.draw(seed)
    sim = Simulation(sc, seed, agents=make_agents(sc, drawn, mode, seed), trial=drawn)
    log = RunLog(digits=CONTROL_DIGITS)

    def on_tick(s, controls):
        d = getattr(s.agents[s.ego], "last_decision", None)
        log.tick(s.world.tick - 1, controls, d if d is not None and d.tick == s.world.tick - 1 else None)

    result = sim.run(on_tick)
    decisions = [(d.tick, d.a_acc, d.a_cpod, repr(d.planner.lower), repr(d.planner.upper), d.planner.trials)
                 for d in result.decisions]
    return log.controls_digest, decisions


CASES = [("t_junction", "cpod", "hypotheses"), ("t_junction", "cpod", "paper"),
         ("single_lane", "cpod", "hypotheses"), ("single_lane", "cpod", "paper"),
         ("t_junction", "cpwo", "hypotheses"), ("t_junction", "cpw", "hypotheses"),
         ("t_junction", "rule", "hypotheses")]

EXPECTED = {  # case: (digest of the controls, [(tick, a_acc, a_cpod, repr(lower), repr(upper), trials), ...])
    ('t_junction', 'cpod', 'hypotheses'): (
        '37679084f7846c0e83f56e4a8d1b6a894dc4ce1510fae2be679bb9339eb76f92',
        [
            (0, 'CONSTANT', 'DEACTIVE', '5.488349661488899', '7.697028546900491', 40),
            (5, 'CONSTANT', 'DEACTIVE', '5.913128900756674', '7.698168931097488', 40),
            (10, 'CONSTANT', 'DEACTIVE', '5.955926640510802', '7.676849087087455', 40),
            (15, 'CONSTANT', 'DEACTIVE', '5.688704878064527', '7.679501093777172', 40),
            (20, 'CONSTANT', 'DEACTIVE', '5.507334783928177', '7.633049196473243', 40),
            (25, 'CONSTANT', 'DEACTIVE', '5.436351291975839', '7.638531394285609', 40),
            (30, 'ACCELERATE', 'DEACTIVE', '5.202420152193371', '7.6166879692304175', 40),
            (35, 'CONSTANT', 'DEACTIVE', '4.814692391074436', '7.725975147009773', 40),
            (40, 'CONSTANT', 'DEACTIVE', '4.457322581238584', '7.744273527422189', 40),
            (45, 'CONSTANT', 'DEACTIVE', '4.600358246765431', '7.776198703646198', 40),
            (50, 'CONSTANT', 'DEACTIVE', '5.085460762281363', '7.874920670118166', 40),
            (55, 'ACCELERATE', 'DEACTIVE', '4.640204412113894', '7.896039085837933', 40),
            (60, 'DECELERATE', 'DEACTIVE', '4.148325136660381', '8.127531105215198', 40),
            (65, 'ACCELERATE', 'DEACTIVE', '4.8556441602587865', '9.642496715022347', 40),
            (70, 'CONSTANT', 'DEACTIVE', '1.4103979907000923', '11.574001049779321', 40),
            (75, 'DECELERATE', 'DEACTIVE', '0.4875103289255338', '10.476210889257013', 40),
            (80, 'DECELERATE', 'DEACTIVE', '0.2641432435440786', '9.290395558241768', 40),
            (85, 'CONSTANT', 'DEACTIVE', '0.20396550529133492', '7.837652581999548', 40),
            (90, 'DECELERATE', 'DEACTIVE', '-0.05496785517231386', '4.6257575244335305', 40),
            (95, 'CONSTANT', 'DEACTIVE', '0.022878784492377197', '4.650880757797538', 40),
            (100, 'DECELERATE', 'DEACTIVE', '-0.060903629559427644', '4.254768730343645', 40),
            (105, 'CONSTANT', 'DEACTIVE', '-0.00876481169642553', '4.263285176657448', 40),
            (110, 'CONSTANT', 'DEACTIVE', '0.06788674542973296', '4.2573385255654275', 40),
            (115, 'CONSTANT', 'DEACTIVE', '-0.6385618540968216', '4.025848268812399', 40),
            (120, 'CONSTANT', 'DEACTIVE', '-0.795060517903545', '3.860612685329619', 40),
            (125, 'CONSTANT', 'DEACTIVE', '0.04694282706895028', '4.259400537240131', 40),
            (130, 'CONSTANT', 'DEACTIVE', '0.06974638652028309', '4.300148175968735', 40),
            (135, 'CONSTANT', 'DEACTIVE', '0.061165602090811975', '4.0435307865273895', 40),
        ]),
    ('t_junction', 'cpod', 'paper'): (
        '15656e7bb932ef1db63cff0bfa0dc867380a06a1614e48a0a356185207d4a38b',
        [
            (0, 'CONSTANT', 'DEACTIVE', '5.708860910815361', '7.697028546900491', 40),
            (5, 'CONSTANT', 'DEACTIVE', '6.431682347529313', '7.698168931097489', 40),
            (10, 'CONSTANT', 'DEACTIVE', '6.405316465723627', '7.676849087087459', 40),
            (15, 'CONSTANT', 'DEACTIVE', '6.317820096142455', '7.679501093777172', 40),
            (20, 'CONSTANT', 'DEACTIVE', '6.272014380359243', '7.633049196473242', 40),
            (25, 'CONSTANT', 'DEACTIVE', '6.327266109649001', '7.638531394285608', 40),
            (30, 'ACCELERATE', 'DEACTIVE', '6.1517595078252985', '7.616687969230419', 40),
            (35, 'CONSTANT', 'DEACTIVE', '6.2348230336298', '7.725975147009776', 40),
            (40, 'CONSTANT', 'DEACTIVE', '6.2359278466883925', '7.7442735274221866', 40),
            (45, 'CONSTANT', 'DEACTIVE', '6.298330266452377', '7.776198703646198', 40),
            (50, 'CONSTANT', 'DEACTIVE', '6.836955520641164', '7.8749206701181675', 40),
            (55, 'ACCELERATE', 'DEACTIVE', '6.426454179907291', '7.896039085837933', 40),
            (60, 'CONSTANT', 'DEACTIVE', '6.754717522273488', '8.1275311052152', 40),
            (65, 'CONSTANT', 'DEACTIVE', '8.216439451852493', '11.97903396920205', 40),
            (70, 'CONSTANT', 'ACTIVE', '4.367641027621679', '12.097834719993536', 40),
            (75, 'DECELERATE', 'ACTIVE', '-402.4467323713185', '-267.4433138987373', 40),
            (80, 'DECELERATE', 'ACTIVE', '-446.5135125104577', '-446.46868997495875', 40),
            (85, 'DECELERATE', 'ACTIVE', '-474.95878099543955', '-474.95878099543955', 3),
            (90, 'DECELERATE', 'ACTIVE', '-500.43524378179796', '-500.43524378179796', 1),
            (95, 'DECELERATE', 'ACTIVE', '-500.00000000000006', '-500.00000000000006', 1),
            (100, 'DECELERATE', 'ACTIVE', '-500.00000000000006', '-500.00000000000006', 1),
            (105, 'DECELERATE', 'ACTIVE', '-500.00000000000006', '-500.00000000000006', 1),
            (110, 'CONSTANT', 'ACTIVE', '-1.1799523194038946', '4.120127456800729', 40),
            (115, 'DECELERATE', 'ACTIVE', '-500.00000000000006', '-500.00000000000006', 1),
            (120, 'DECELERATE', 'ACTIVE', '-500.00000000000006', '-500.00000000000006', 1),
            (125, 'DECELERATE', 'ACTIVE', '-500.00000000000006', '-500.00000000000006', 1),
            (130, 'DECELERATE', 'ACTIVE', '-500.00000000000006', '-500.00000000000006', 1),
            (135, 'CONSTANT', 'ACTIVE', '-1.1727208524878727', '4.0836581280479844', 40),
        ]),
    ('single_lane', 'cpod', 'hypotheses'): (
        '53ebb5b6b052913091717fcaf0c4a38217670718d86e47e49ee944892e263ee2',
        [
            (0, 'DECELERATE', 'DEACTIVE', '6.0727188698103', '12.71524544885065', 40),
            (5, 'ACCELERATE', 'DEACTIVE', '9.10194206131288', '12.172597440959587', 40),
            (10, 'CONSTANT', 'DEACTIVE', '8.817319611165923', '12.343635520600023', 40),
            (15, 'ACCELERATE', 'DEACTIVE', '9.05567837654927', '12.35980594131865', 40),
            (20, 'ACCELERATE', 'DEACTIVE', '9.60463716766594', '12.59478964667671', 40),
            (25, 'ACCELERATE', 'DEACTIVE', '9.100580757356552', '12.73028043264697', 40),
            (30, 'CONSTANT', 'DEACTIVE', '9.222558726808918', '12.830280332646968', 40),
            (35, 'CONSTANT', 'DEACTIVE', '9.948677562474167', '12.811104730759528', 40),
            (40, 'CONSTANT', 'DEACTIVE', '9.521194505917972', '12.764862612100584', 40),
            (45, 'CONSTANT', 'DEACTIVE', '9.668149917064056', '12.792482839658387', 40),
            (50, 'CONSTANT', 'DEACTIVE', '9.955914392495941', '12.822788913198774', 40),
            (55, 'CONSTANT', 'DEACTIVE', '9.676626472982543', '12.82626226347952', 40),
            (60, 'CONSTANT', 'DEACTIVE', '9.526248336263038', '12.803720465728349', 40),
            (65, 'CONSTANT', 'DEACTIVE', '9.530868572284698', '12.79100459587126', 40),
            (70, 'CONSTANT', 'DEACTIVE', '8.60546703576881', '12.768771821889976', 40),
            (75, 'DECELERATE', 'DEACTIVE', '8.947099634341537', '12.758945092518994', 40),
            (80, 'ACCELERATE', 'DEACTIVE', '7.488810578740749', '12.331652624963871', 40),
            (85, 'ACCELERATE', 'DEACTIVE', '9.05369082946009', '12.489582393469286', 40),
            (90, 'DECELERATE', 'DEACTIVE', '3.3521540062525883', '12.69690375113627', 40),
            (95, 'DECELERATE', 'DEACTIVE', '5.59372483738964', '12.084753117673896', 40),
            (100, 'DECELERATE', 'DEACTIVE', '1.420490871186033', '11.17459515992742', 40),
            (105, 'CONSTANT', 'DEACTIVE', '1.2801296724905125', '9.835939091593326', 40),
            (110, 'DECELERATE', 'DEACTIVE', '0.7900027186645878', '8.49154651443031', 40),
            (115, 'CONSTANT', 'DEACTIVE', '1.5548074256424762', '8.444012659608234', 40),
            (120, 'CONSTANT', 'DEACTIVE', '0.6157395574048403', '6.696168737777393', 40),
            (125, 'DECELERATE', 'DEACTIVE', '0.21877835193622025', '4.263240617915175', 40),
            (130, 'DECELERATE', 'DEACTIVE', '0.3420718764680228', '4.308198739531389', 40),
            (135, 'DECELERATE', 'DEACTIVE', '0.1881311889701097', '4.077525881178388', 40),
        ]),
    ('single_lane', 'cpod', 'paper'): (
        'ecdf1f9fd9a552c406ecba92e9d12bc1b2833ff726ab09896ee791b867387a51',
        [
            (0, 'ACCELERATE', 'DEACTIVE', '9.71047391118828', '12.71524544885065', 40),
            (5, 'CONSTANT', 'DEACTIVE', '10.389189059797161', '12.830280332646973', 40),
            (10, 'CONSTANT', 'DEACTIVE', '10.333872060190787', '12.79115450902526', 40),
            (15, 'CONSTANT', 'DEACTIVE', '10.47196254329592', '12.801450866584284', 40),
            (20, 'CONSTANT', 'DEACTIVE', '10.535940582460764', '12.830280332646973', 40),
            (25, 'CONSTANT', 'DEACTIVE', '10.316297218897727', '12.797322605143458', 40),
            (30, 'CONSTANT', 'DEACTIVE', '10.441245231810745', '12.795673557054952', 40),
            (35, 'CONSTANT', 'DEACTIVE', '10.281649223941729', '12.777560376051982', 40),
            (40, 'ACCELERATE', 'DEACTIVE', '10.236116663095826', '12.73131825739304', 40),
            (45, 'CONSTANT', 'DEACTIVE', '10.537126673237928', '12.797856064665991', 40),
            (50, 'CONSTANT', 'DEACTIVE', '10.427636163298406', '12.828162138206368', 40),
            (55, 'CONSTANT', 'DEACTIVE', '10.29312636203941', '12.830280332646971', 40),
            (60, 'CONSTANT', 'DEACTIVE', '10.77444036060286', '12.807738634895793', 40),
            (65, 'CONSTANT', 'DEACTIVE', '10.899368976631202', '12.795022765038718', 40),
            (70, 'CONSTANT', 'DEACTIVE', '10.425357510730985', '12.772789991057428', 40),
            (75, 'CONSTANT', 'DEACTIVE', '10.539756438800227', '12.762963261686446', 40),
            (80, 'CONSTANT', 'DEACTIVE', '10.364926498798878', '12.792351432825216', 40),
            (85, 'CONSTANT', 'ACTIVE', '9.295236726204493', '12.762241284541643', 40),
            (90, 'DECELERATE', 'ACTIVE', '2.7536013511526214', '12.79368763058035', 40),
            (95, 'DECELERATE', 'ACTIVE', '-190.71504242065592', '10.34653836566951', 40),
            (100, 'DECELERATE', 'ACTIVE', '0.5747072167015262', '11.546783055931975', 40),
            (105, 'DECELERATE', 'ACTIVE', '-9.586639279492308', '-2.636748985135177', 40),
            (110, 'DECELERATE', 'ACTIVE', '-505.7785533247394', '-505.5991006201473', 40),
            (115, 'DECELERATE', 'ACTIVE', '-0.36009352139373346', '5.295437366661456', 40),
            (120, 'DECELERATE', 'ACTIVE', '-1.205571363083563', '4.077525881178387', 40),
            (125, 'CONSTANT', 'ACTIVE', '-0.18525000000000005', '4.397395664398302', 40),
            (130, 'CONSTANT', 'ACTIVE', '0.0', '4.397395664398302', 40),
            (135, 'CONSTANT', 'ACTIVE', '-0.027350567602637866', '4.40589368903652', 40),
        ]),
    ('t_junction', 'cpwo', 'hypotheses'): (
        '37679084f7846c0e83f56e4a8d1b6a894dc4ce1510fae2be679bb9339eb76f92',
        [
            (0, 'CONSTANT', 'DEACTIVE', '5.488349661488899', '7.697028546900491', 40),
            (5, 'CONSTANT', 'DEACTIVE', '5.913128900756674', '7.698168931097488', 40),
            (10, 'CONSTANT', 'DEACTIVE', '5.955926640510802', '7.676849087087455', 40),
            (15, 'CONSTANT', 'DEACTIVE', '5.6928124431593865', '7.679501093777172', 40),
            (20, 'CONSTANT', 'DEACTIVE', '5.507334783928177', '7.633049196473243', 40),
            (25, 'CONSTANT', 'DEACTIVE', '5.437058161685418', '7.638531394285609', 40),
            (30, 'ACCELERATE', 'DEACTIVE', '5.202420152193371', '7.6166879692304175', 40),
            (35, 'CONSTANT', 'DEACTIVE', '4.814692391074436', '7.725975147009773', 40),
            (40, 'CONSTANT', 'DEACTIVE', '4.457832585709103', '7.744273527422189', 40),
            (45, 'CONSTANT', 'DEACTIVE', '4.610989544353551', '7.776198703646198', 40),
            (50, 'CONSTANT', 'DEACTIVE', '5.08151173379015', '7.874920670118166', 40),
            (55, 'ACCELERATE', 'DEACTIVE', '4.640204412113894', '7.896039085837933', 40),
            (60, 'DECELERATE', 'DEACTIVE', '4.148325136660381', '8.127531105215198', 40),
            (65, 'ACCELERATE', 'DEACTIVE', '4.8556441602587865', '9.642496715022347', 40),
            (70, 'CONSTANT', 'DEACTIVE', '1.4103979907000923', '10.85286404879264', 40),
            (75, 'DECELERATE', 'DEACTIVE', '0.5118123040485011', '5.918663625932705', 40),
            (80, 'DECELERATE', 'DEACTIVE', '0.26623067725112837', '4.649700777531023', 40),
            (85, 'CONSTANT', 'DEACTIVE', '0.26506879466812655', '4.294442688726634', 40),
            (90, 'DECELERATE', 'DEACTIVE', '-0.05496785517231386', '3.7111766374871094', 40),
            (95, 'CONSTANT', 'DEACTIVE', '0.03514077327377838', '4.063755504705071', 40),
            (100, 'DECELERATE', 'DEACTIVE', '-0.060903629559427644', '3.92348439226493', 40),
            (105, 'CONSTANT', 'DEACTIVE', '-0.00876481169642553', '3.8596351322647924', 40),
            (110, 'CONSTANT', 'DEACTIVE', '0.06788674542973296', '3.9242191228656864', 40),
            (115, 'CONSTANT', 'DEACTIVE', '-0.4818932274723857', '3.6967684261692337', 40),
            (120, 'CONSTANT', 'DEACTIVE', '-0.6695364464863105', '3.4845057428373316', 40),
            (125, 'CONSTANT', 'DEACTIVE', '0.04694282706895028', '3.769870898819831', 40),
            (130, 'CONSTANT', 'DEACTIVE', '0.06974638652028309', '3.740207260275628', 40),
            (135, 'CONSTANT', 'DEACTIVE', '0.06116560209081199', '3.661465588640084', 40),
        ]),
    ('t_junction', 'cpw', 'hypotheses'): (
        '67127869390aa17a934f0e6ca7439f3892987d1c0362a5a182e6beb348133922',
        [
            (0, 'CONSTANT', 'ACTIVE', '5.488349661488899', '7.697028546900491', 40),
            (5, 'CONSTANT', 'ACTIVE', '5.888402011634332', '7.698168931097488', 40),
            (10, 'CONSTANT', 'ACTIVE', '5.882378676577721', '7.676849087087455', 40),
            (15, 'CONSTANT', 'ACTIVE', '5.730902694543926', '7.679501093777172', 40),
            (20, 'CONSTANT', 'ACTIVE', '5.465109341690033', '7.633049196473243', 40),
            (25, 'CONSTANT', 'ACTIVE', '5.391657566772867', '7.638531394285609', 40),
            (30, 'ACCELERATE', 'ACTIVE', '5.181919939589119', '7.6166879692304175', 40),
            (35, 'CONSTANT', 'ACTIVE', '4.795271902833274', '7.725975147009773', 40),
            (40, 'CONSTANT', 'ACTIVE', '4.611981800674605', '7.744273527422187', 40),
            (45, 'CONSTANT', 'ACTIVE', '4.6886537274757965', '7.776198703646199', 40),
            (50, 'CONSTANT', 'ACTIVE', '4.620056691006159', '7.874920670118164', 40),
            (55, 'ACCELERATE', 'ACTIVE', '4.684057203053013', '7.896039085837935', 40),
            (60, 'CONSTANT', 'ACTIVE', '4.95316966730728', '8.127531105215196', 40),
            (65, 'DECELERATE', 'ACTIVE', '1.2554475085966088', '11.507779679797475', 40),
            (70, 'CONSTANT', 'ACTIVE', '1.1260514765900964', '10.492687153891', 40),
            (75, 'CONSTANT', 'ACTIVE', '0.6445848632521315', '7.958608585439881', 40),
            (80, 'DECELERATE', 'ACTIVE', '0.15291357616246556', '3.9271937129736916', 40),
            (85, 'DECELERATE', 'ACTIVE', '-0.027127602401868477', '4.02597405246521', 40),
            (90, 'DECELERATE', 'ACTIVE', '-0.09192921358289513', '3.711667052209863', 40),
            (95, 'CONSTANT', 'ACTIVE', '-0.7705088308587097', '3.8443859862970218', 40),
            (100, 'CONSTANT', 'ACTIVE', '0.032260423067030905', '4.04885342586303', 40),
            (105, 'CONSTANT', 'ACTIVE', '0.04275823400994798', '3.9365672640572082', 40),
            (110, 'CONSTANT', 'ACTIVE', '0.03205464273998934', '3.953598881207102', 40),
            (115, 'CONSTANT', 'ACTIVE', '0.03527732781079147', '3.9699538216961283', 40),
            (120, 'CONSTANT', 'ACTIVE', '-0.7341452320348758', '3.725340266195368', 40),
            (125, 'CONSTANT', 'ACTIVE', '0.11200728897098558', '4.1123713299660825', 40),
            (130, 'CONSTANT', 'ACTIVE', '0.05820042235580055', '3.762312067190005', 40),
            (135, 'CONSTANT', 'ACTIVE', '0.06522361366122789', '4.044477417725165', 40),
        ]),
    ('t_junction', 'rule', 'hypotheses'): (
        '37679084f7846c0e83f56e4a8d1b6a894dc4ce1510fae2be679bb9339eb76f92',
        [
            (0, 'CONSTANT', 'DEACTIVE', '5.488349661488899', '7.697028546900491', 40),
            (5, 'CONSTANT', 'DEACTIVE', '5.913128900756674', '7.698168931097488', 40),
            (10, 'CONSTANT', 'DEACTIVE', '5.955926640510802', '7.676849087087455', 40),
            (15, 'CONSTANT', 'DEACTIVE', '5.6928124431593865', '7.679501093777172', 40),
            (20, 'CONSTANT', 'DEACTIVE', '5.507334783928177', '7.633049196473243', 40),
            (25, 'CONSTANT', 'DEACTIVE', '5.437058161685418', '7.638531394285609', 40),
            (30, 'ACCELERATE', 'ACTIVE', '5.247340838759196', '7.6166879692304175', 40),
            (35, 'CONSTANT', 'DEACTIVE', '4.801614164346044', '7.725975147009773', 40),
            (40, 'CONSTANT', 'DEACTIVE', '4.457832585709103', '7.744273527422189', 40),
            (45, 'CONSTANT', 'DEACTIVE', '4.610989544353551', '7.776198703646198', 40),
            (50, 'CONSTANT', 'DEACTIVE', '5.08151173379015', '7.874920670118166', 40),
            (55, 'ACCELERATE', 'DEACTIVE', '4.640204412113894', '7.896039085837933', 40),
            (60, 'DECELERATE', 'DEACTIVE', '4.148325136660381', '8.127531105215198', 40),
            (65, 'ACCELERATE', 'ACTIVE', '5.585522814565872', '9.642496715022347', 40),
            (70, 'CONSTANT', 'ACTIVE', '1.175257526311538', '10.888312743748992', 40),
            (75, 'DECELERATE', 'ACTIVE', '0.504691733490748', '7.6084542832390145', 40),
            (80, 'DECELERATE', 'ACTIVE', '0.1935085805733737', '6.040252462436522', 40),
            (85, 'CONSTANT', 'ACTIVE', '0.15973591848262675', '5.509845440415607', 40),
            (90, 'DECELERATE', 'ACTIVE', '-0.07437422149883531', '4.021150063483152', 40),
            (95, 'CONSTANT', 'ACTIVE', '0.031554934611424314', '3.903358082975417', 40),
            (100, 'DECELERATE', 'ACTIVE', '-0.07203326264375337', '3.8418184931506887', 40),
            (105, 'CONSTANT', 'ACTIVE', '0.02514247035094927', '4.0511149491645995', 40),
            (110, 'CONSTANT', 'ACTIVE', '0.033907033306040765', '3.9895617728490906', 40),
            (115, 'CONSTANT', 'ACTIVE', '-0.45933566186872754', '3.8865404350852453', 40),
            (120, 'CONSTANT', 'ACTIVE', '-0.6371365316045561', '3.6591174846100665', 40),
            (125, 'CONSTANT', 'ACTIVE', '0.0735033081843595', '4.0464305103781255', 40),
            (130, 'CONSTANT', 'ACTIVE', '0.08450624187855812', '4.0901844806879835', 40),
            (135, 'CONSTANT', 'ACTIVE', '0.06420022414747355', '4.0435307865273895', 40),
        ]),
}


# The bounds are sums over particles, some of them by BLAS (``np.dot``), whose kernel, and so its order of
# summation, OpenBLAS picks by the CPU: on another CPU family a bound may differ in its last bits (seen: one ulp,
# 6.836955520641165 against ...164, on an AVX2-only AMD EPYC against the literals' machine). The actions, trial
# counts and controls must still be the same; the bounds agree to this relative tolerance, far below any change
# that a refactoring could make and go unnoticed (the smallest bound moves of a model change are ~1e-4).
BOUND_RTOL = 1e-12


def same_decisions(got, want) -> bool:
    """Equal actions, ticks and trial counts; bounds equal to within :data:`BOUND_RTOL` (see above)."""
    return len(got) == len(want) and all(
        g[:3] == w[:3] and g[5] == w[5]
        and all(abs(float(a) - float(b)) <= BOUND_RTOL * max(abs(float(b)), 1.0) for a, b in zip(g[3:5], w[3:5]))
        for g, w in zip(got, want))


def test_the_comparison_tolerates_last_bits_and_nothing_more():
    want = [(5, 'CONSTANT', 'DEACTIVE', '6.836955520641165', '7.8749206701181675', 40)]
    assert same_decisions([(5, 'CONSTANT', 'DEACTIVE', '6.836955520641164', '7.8749206701181675', 40)], want)
    assert not same_decisions([(5, 'CONSTANT', 'DEACTIVE', '6.8369555206', '7.8749206701181675', 40)], want)
    assert not same_decisions([(5, 'CONSTANT', 'ACTIVE', '6.836955520641165', '7.8749206701181675', 40)], want)
    assert not same_decisions([(5, 'CONSTANT', 'DEACTIVE', '6.836955520641165', '7.8749206701181675', 39)], want)
    assert not same_decisions(want * 2, want)


@pytest.mark.parametrize("case", CASES, ids=["-".join(c) for c in CASES])
def test_the_trial_decides_and_drives_as_it_did(case):
    digest, decisions = trial(*case)
    want_digest, want_decisions = EXPECTED[case]
    assert same_decisions(decisions, want_decisions), (decisions, want_decisions)
    assert digest == want_digest


if __name__ == "__main__":
    for case in CASES:
        print(f"    {case!r}: {trial(*case)!r},")
