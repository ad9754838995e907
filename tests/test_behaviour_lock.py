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
of unseen traffic and planning switch rate (``scenarios/single_lane.toml``); every case, when issues 25 and 26
changed the model (observed braking goes on, a crossing crash at any moment of a step, a violator let pass,
standing vehicles that hide, every prior by the likelihood of its traffic, the single lane's goal) and bounded a
decision's rollout work.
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
        '48c04851b5a458364723663176e8a52178035f970f5140e59ad3ccc65d240746',
        [
            (0, 'CONSTANT', 'DEACTIVE', '5.662882366924786', '7.697028546900491', 40),
            (5, 'CONSTANT', 'DEACTIVE', '6.243026331658249', '7.698168931097488', 40),
            (10, 'CONSTANT', 'DEACTIVE', '6.263873672539581', '7.676849087087455', 40),
            (15, 'CONSTANT', 'DEACTIVE', '6.108316227896978', '7.679501093777172', 40),
            (20, 'CONSTANT', 'DEACTIVE', '6.189329617283369', '7.633049196473243', 40),
            (25, 'CONSTANT', 'DEACTIVE', '5.879875553613829', '7.638531394285609', 40),
            (30, 'ACCELERATE', 'DEACTIVE', '5.760003344753569', '7.6166879692304175', 40),
            (35, 'CONSTANT', 'DEACTIVE', '5.344261022147702', '7.725975147009773', 40),
            (40, 'CONSTANT', 'DEACTIVE', '5.610144286301324', '7.744273527422188', 40),
            (45, 'CONSTANT', 'DEACTIVE', '5.595647472475857', '7.776198703646196', 40),
            (50, 'CONSTANT', 'DEACTIVE', '5.902062267850085', '7.874920670118165', 40),
            (55, 'ACCELERATE', 'DEACTIVE', '5.963933845811385', '7.896039085837933', 40),
            (60, 'CONSTANT', 'DEACTIVE', '5.251258761332192', '8.127531105215194', 40),
            (65, 'CONSTANT', 'DEACTIVE', '6.125179085044642', '11.979033969202046', 40),
            (70, 'DECELERATE', 'DEACTIVE', '0.618047302130919', '11.727193014541722', 40),
            (75, 'DECELERATE', 'DEACTIVE', '0.4165749705109401', '10.131409738980295', 34),
            (80, 'CONSTANT', 'DEACTIVE', '0.24258115268367716', '8.255352479496848', 40),
            (85, 'DECELERATE', 'DEACTIVE', '-0.052508852470357', '8.132262114637568', 39),
            (90, 'DECELERATE', 'DEACTIVE', '-0.09999999999999999', '3.9724386007519907', 14),
            (95, 'CONSTANT', 'DEACTIVE', '-0.9699074405307051', '4.17753449378179', 40),
            (100, 'CONSTANT', 'DEACTIVE', '0.0022280741647540793', '4.25935649147951', 40),
            (105, 'CONSTANT', 'DEACTIVE', '0.0028785273889050736', '4.18373324137591', 40),
            (110, 'CONSTANT', 'DEACTIVE', '0.0', '4.255466316840039', 39),
            (115, 'CONSTANT', 'DEACTIVE', '-0.001230035549859503', '4.3011067231892675', 40),
            (120, 'CONSTANT', 'DEACTIVE', '-0.8609560576517201', '3.851153876343565', 27),
            (125, 'CONSTANT', 'DEACTIVE', '0.04188194296258775', '4.317937240915836', 14),
            (130, 'CONSTANT', 'DEACTIVE', '0.0', '4.231406310334453', 21),
            (135, 'CONSTANT', 'DEACTIVE', '0.0', '4.254750167123861', 7),
        ]),
    ('t_junction', 'cpod', 'paper'): (
        '48c04851b5a458364723663176e8a52178035f970f5140e59ad3ccc65d240746',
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
            (50, 'CONSTANT', 'DEACTIVE', '6.836955520641165', '7.8749206701181675', 40),
            (55, 'ACCELERATE', 'DEACTIVE', '6.426454179907291', '7.896039085837933', 40),
            (60, 'CONSTANT', 'DEACTIVE', '6.754717522273488', '8.1275311052152', 40),
            (65, 'CONSTANT', 'DEACTIVE', '8.216439451852493', '11.97903396920205', 40),
            (70, 'DECELERATE', 'ACTIVE', '0.7308190465447099', '12.097834719993536', 40),
            (75, 'DECELERATE', 'ACTIVE', '0.14654717361649763', '11.753770174134495', 40),
            (80, 'CONSTANT', 'ACTIVE', '0.24258115268367733', '10.871671834005143', 40),
            (85, 'DECELERATE', 'ACTIVE', '-0.053266591047857983', '10.432251224409828', 40),
            (90, 'DECELERATE', 'ACTIVE', '-0.10000000000000002', '4.376427174011188', 40),
            (95, 'CONSTANT', 'ACTIVE', '-0.8840604052916798', '4.350239769328813', 40),
            (100, 'CONSTANT', 'ACTIVE', '0.0', '4.259356491479511', 40),
            (105, 'CONSTANT', 'ACTIVE', '0.0', '4.259463799507073', 40),
            (110, 'CONSTANT', 'ACTIVE', '0.0', '4.255466316840038', 40),
            (115, 'CONSTANT', 'ACTIVE', '0.014341448061170313', '4.301106723189268', 40),
            (120, 'CONSTANT', 'ACTIVE', '-0.9919794264098524', '4.265732566316886', 40),
            (125, 'CONSTANT', 'ACTIVE', '0.050091409551828954', '4.317937240915836', 40),
            (130, 'CONSTANT', 'ACTIVE', '0.0', '4.249298340890285', 40),
            (135, 'CONSTANT', 'ACTIVE', '0.0', '4.254750167123862', 40),
        ]),
    ('single_lane', 'cpod', 'hypotheses'): (
        'dd2a89f18a03c6adabb111bc4a336ba2d9ef4ff659ca72a5901413f27ed0c110',
        [
            (0, 'DECELERATE', 'DEACTIVE', '7.997891874859994', '12.71524544885065', 40),
            (5, 'ACCELERATE', 'DEACTIVE', '10.14030368376824', '12.172597440959589', 40),
            (10, 'CONSTANT', 'DEACTIVE', '8.85711578780737', '12.343635520600023', 40),
            (15, 'ACCELERATE', 'DEACTIVE', '11.093459544025247', '12.35980594131865', 40),
            (20, 'ACCELERATE', 'DEACTIVE', '11.092605869897831', '12.594789646676709', 40),
            (25, 'ACCELERATE', 'DEACTIVE', '10.246180319966346', '12.730280432646973', 40),
            (30, 'CONSTANT', 'DEACTIVE', '11.280199630165782', '12.830280332646971', 40),
            (35, 'CONSTANT', 'DEACTIVE', '10.952220903008033', '12.811104730759528', 40),
            (40, 'CONSTANT', 'DEACTIVE', '10.890811143660395', '12.764862612100583', 40),
            (45, 'CONSTANT', 'DEACTIVE', '10.837926024185377', '12.792482839658387', 40),
            (50, 'CONSTANT', 'DEACTIVE', '10.725961127426107', '12.822788913198776', 40),
            (55, 'CONSTANT', 'DEACTIVE', '10.888108631193013', '12.82626226347952', 40),
            (60, 'CONSTANT', 'DEACTIVE', '10.912605244920664', '12.803720465728352', 40),
            (65, 'CONSTANT', 'DEACTIVE', '10.948529206343864', '12.791004595871263', 40),
            (70, 'CONSTANT', 'DEACTIVE', '6.261011747929951', '12.768771821889974', 40),
            (75, 'CONSTANT', 'DEACTIVE', '5.204795825180309', '12.758945092518994', 40),
            (80, 'CONSTANT', 'DEACTIVE', '5.034654890326675', '12.788333263657771', 40),
            (85, 'DECELERATE', 'DEACTIVE', '2.562461819072433', '12.761432809400457', 40),
            (90, 'DECELERATE', 'DEACTIVE', '1.6023490151636086', '12.353848875235405', 40),
            (95, 'CONSTANT', 'DEACTIVE', '1.9583396478792623', '11.498818241250303', 40),
            (100, 'DECELERATE', 'DEACTIVE', '0.8559040722383909', '10.434434776573767', 40),
            (105, 'CONSTANT', 'DEACTIVE', '0.8442601469856369', '9.615709651877797', 40),
            (110, 'DECELERATE', 'DEACTIVE', '-0.5546989015107436', '7.214965092081334', 40),
            (115, 'DECELERATE', 'DEACTIVE', '0.3450407442238149', '7.195728006799401', 40),
            (120, 'CONSTANT', 'DEACTIVE', '0.15342648230930836', '5.800947931387774', 40),
            (125, 'DECELERATE', 'DEACTIVE', '-0.1067406300637021', '4.476665382615066', 24),
            (130, 'CONSTANT', 'DEACTIVE', '0.00047587963774523576', '5.072571258172697', 24),
            (135, 'DECELERATE', 'DEACTIVE', '-0.09102949817448851', '4.077525881178388', 20),
        ]),
    ('single_lane', 'cpod', 'paper'): (
        '8e58e1630b1d9a1f64b9e048b3f66b7185bc93547d974c70b398b686dd0df29a',
        [
            (0, 'ACCELERATE', 'DEACTIVE', '9.71047391118828', '12.71524544885065', 40),
            (5, 'CONSTANT', 'DEACTIVE', '10.430914968418355', '12.830280332646973', 40),
            (10, 'CONSTANT', 'DEACTIVE', '10.351744842189683', '12.79115450902526', 40),
            (15, 'CONSTANT', 'DEACTIVE', '10.502622588830995', '12.801450866584284', 40),
            (20, 'CONSTANT', 'DEACTIVE', '10.378113849469976', '12.830280332646973', 40),
            (25, 'CONSTANT', 'DEACTIVE', '10.321904589617695', '12.797322605143458', 40),
            (30, 'CONSTANT', 'DEACTIVE', '10.47862326645805', '12.795673557054952', 40),
            (35, 'CONSTANT', 'DEACTIVE', '10.290035093884867', '12.777560376051982', 40),
            (40, 'ACCELERATE', 'DEACTIVE', '10.242196487591192', '12.73131825739304', 40),
            (45, 'CONSTANT', 'DEACTIVE', '10.34653924652713', '12.797856064665991', 40),
            (50, 'CONSTANT', 'DEACTIVE', '10.356524817553087', '12.828162138206368', 40),
            (55, 'CONSTANT', 'DEACTIVE', '10.311750187951061', '12.830280332646971', 40),
            (60, 'CONSTANT', 'DEACTIVE', '10.621322850786811', '12.807738634895793', 40),
            (65, 'CONSTANT', 'DEACTIVE', '10.947477883521398', '12.795022765038716', 40),
            (70, 'CONSTANT', 'DEACTIVE', '6.708239774661653', '12.772789991057428', 40),
            (75, 'DECELERATE', 'DEACTIVE', '5.27392355857804', '12.762963261686446', 40),
            (80, 'CONSTANT', 'DEACTIVE', '4.596392878276982', '12.337963156196274', 40),
            (85, 'CONSTANT', 'DEACTIVE', '2.5674637149560575', '12.295716015848939', 40),
            (90, 'DECELERATE', 'ACTIVE', '1.6655183919272212', '12.360159406467801', 40),
            (95, 'CONSTANT', 'ACTIVE', '1.384274182359229', '11.50709418985322', 40),
            (100, 'DECELERATE', 'ACTIVE', '0.5555067958030573', '11.573140261598974', 40),
            (105, 'DECELERATE', 'ACTIVE', '0.48424977435541017', '10.237785348853604', 40),
            (110, 'DECELERATE', 'ACTIVE', '0.08076278270452965', '8.761894821155565', 40),
            (115, 'CONSTANT', 'ACTIVE', '0.24180137661035322', '7.434948391193611', 40),
            (120, 'DECELERATE', 'ACTIVE', '-0.09924700653971767', '7.311454710153126', 40),
            (125, 'CONSTANT', 'ACTIVE', '-0.005735669349336975', '5.542682142750501', 40),
            (130, 'CONSTANT', 'ACTIVE', '-0.0027925307370528923', '5.580443436401897', 40),
            (135, 'CONSTANT', 'ACTIVE', '-0.0008554411392443367', '5.6052968391015305', 40),
        ]),
    ('t_junction', 'cpwo', 'hypotheses'): (
        '48c04851b5a458364723663176e8a52178035f970f5140e59ad3ccc65d240746',
        [
            (0, 'CONSTANT', 'DEACTIVE', '5.662882366924786', '7.697028546900491', 40),
            (5, 'CONSTANT', 'DEACTIVE', '6.243026331658249', '7.698168931097488', 40),
            (10, 'CONSTANT', 'DEACTIVE', '6.263873672539581', '7.676849087087455', 40),
            (15, 'CONSTANT', 'DEACTIVE', '6.108316227896978', '7.679501093777172', 40),
            (20, 'CONSTANT', 'DEACTIVE', '6.189329617283369', '7.633049196473243', 40),
            (25, 'CONSTANT', 'DEACTIVE', '5.8800987079378695', '7.638531394285609', 40),
            (30, 'ACCELERATE', 'DEACTIVE', '5.760003344753569', '7.6166879692304175', 40),
            (35, 'CONSTANT', 'DEACTIVE', '5.344261022147702', '7.725975147009773', 40),
            (40, 'CONSTANT', 'DEACTIVE', '5.610144286301324', '7.744273527422188', 40),
            (45, 'CONSTANT', 'DEACTIVE', '5.595647472475857', '7.776198703646196', 40),
            (50, 'CONSTANT', 'DEACTIVE', '5.705850935605562', '7.874920670118165', 40),
            (55, 'ACCELERATE', 'DEACTIVE', '5.963933845811385', '7.896039085837933', 40),
            (60, 'CONSTANT', 'DEACTIVE', '5.251258761332192', '8.127531105215194', 40),
            (65, 'CONSTANT', 'DEACTIVE', '6.125179085044642', '11.979033969202046', 40),
            (70, 'DECELERATE', 'DEACTIVE', '0.8966966066983038', '10.769175318283581', 40),
            (75, 'DECELERATE', 'DEACTIVE', '0.4287311860210561', '5.009569185350222', 40),
            (80, 'CONSTANT', 'DEACTIVE', '0.24258115268367716', '4.115617401011467', 40),
            (85, 'DECELERATE', 'DEACTIVE', '-0.042631177247838964', '3.769854809196324', 22),
            (90, 'DECELERATE', 'DEACTIVE', '-0.09999999999999999', '3.744016420838407', 14),
            (95, 'CONSTANT', 'DEACTIVE', '-0.8895449898315714', '3.840472636946831', 40),
            (100, 'CONSTANT', 'DEACTIVE', '0.0022280741647540798', '3.946388666905534', 40),
            (105, 'CONSTANT', 'DEACTIVE', '0.002878527388905074', '3.8441660790551353', 40),
            (110, 'CONSTANT', 'DEACTIVE', '0.0', '3.7633629560928425', 35),
            (115, 'CONSTANT', 'DEACTIVE', '-0.001230035549859503', '3.7707534887720575', 40),
            (120, 'CONSTANT', 'DEACTIVE', '-0.7781701701853153', '3.5655205244990107', 21),
            (125, 'CONSTANT', 'DEACTIVE', '0.04188194296258775', '3.920633034712813', 18),
            (130, 'CONSTANT', 'DEACTIVE', '0.0', '3.82591176891603', 17),
            (135, 'CONSTANT', 'DEACTIVE', '0.0', '3.942012658767667', 12),
        ]),
    ('t_junction', 'cpw', 'hypotheses'): (
        '67127869390aa17a934f0e6ca7439f3892987d1c0362a5a182e6beb348133922',
        [
            (0, 'CONSTANT', 'ACTIVE', '5.662595229424787', '7.697028546900491', 40),
            (5, 'CONSTANT', 'ACTIVE', '6.280233782309891', '7.698168931097488', 40),
            (10, 'CONSTANT', 'ACTIVE', '6.165813288618084', '7.676849087087455', 40),
            (15, 'CONSTANT', 'ACTIVE', '6.081131649684566', '7.679501093777172', 40),
            (20, 'CONSTANT', 'ACTIVE', '5.96590990177338', '7.633049196473243', 40),
            (25, 'CONSTANT', 'ACTIVE', '5.904640132721276', '7.638531394285609', 40),
            (30, 'ACCELERATE', 'ACTIVE', '5.787518253734375', '7.6166879692304175', 40),
            (35, 'CONSTANT', 'ACTIVE', '5.319238939812868', '7.725975147009773', 40),
            (40, 'CONSTANT', 'ACTIVE', '5.651567898554578', '7.744273527422188', 40),
            (45, 'CONSTANT', 'ACTIVE', '5.667425846151175', '7.776198703646199', 40),
            (50, 'CONSTANT', 'ACTIVE', '6.158098058546925', '7.874920670118164', 40),
            (55, 'ACCELERATE', 'ACTIVE', '5.996429924975234', '7.896039085837935', 40),
            (60, 'CONSTANT', 'ACTIVE', '5.691006788926141', '8.127531105215198', 40),
            (65, 'DECELERATE', 'ACTIVE', '1.149520211256718', '11.458374165075359', 40),
            (70, 'CONSTANT', 'ACTIVE', '1.084467020257131', '10.15143548189479', 40),
            (75, 'CONSTANT', 'ACTIVE', '0.5955880113643881', '6.687584572702882', 40),
            (80, 'DECELERATE', 'ACTIVE', '0.15068660734432482', '3.836397722311943', 40),
            (85, 'DECELERATE', 'ACTIVE', '-0.048953385458627034', '3.8549391156550312', 40),
            (90, 'DECELERATE', 'ACTIVE', '-0.1', '3.581671728150852', 40),
            (95, 'CONSTANT', 'ACTIVE', '-0.8769857581030724', '3.7877893592558447', 40),
            (100, 'CONSTANT', 'ACTIVE', '0.0', '4.02463858227453', 40),
            (105, 'CONSTANT', 'ACTIVE', '0.0', '3.901963459123978', 40),
            (110, 'CONSTANT', 'ACTIVE', '0.0', '3.9282535466147275', 40),
            (115, 'CONSTANT', 'ACTIVE', '-0.03871865165803826', '3.9482310563878076', 40),
            (120, 'CONSTANT', 'ACTIVE', '-0.8407198889557793', '3.68025924912179', 40),
            (125, 'CONSTANT', 'ACTIVE', '0.04576016800213059', '4.1123713299660825', 40),
            (130, 'CONSTANT', 'ACTIVE', '0.0', '3.7410369853136967', 40),
            (135, 'CONSTANT', 'ACTIVE', '0.0', '4.043550935113455', 40),
        ]),
    ('t_junction', 'rule', 'hypotheses'): (
        '48c04851b5a458364723663176e8a52178035f970f5140e59ad3ccc65d240746',
        [
            (0, 'CONSTANT', 'DEACTIVE', '5.662882366924786', '7.697028546900491', 40),
            (5, 'CONSTANT', 'DEACTIVE', '6.243026331658249', '7.698168931097488', 40),
            (10, 'CONSTANT', 'DEACTIVE', '6.263873672539581', '7.676849087087455', 40),
            (15, 'CONSTANT', 'DEACTIVE', '6.108316227896978', '7.679501093777172', 40),
            (20, 'CONSTANT', 'DEACTIVE', '6.189329617283369', '7.633049196473243', 40),
            (25, 'CONSTANT', 'DEACTIVE', '5.8800987079378695', '7.638531394285609', 40),
            (30, 'ACCELERATE', 'ACTIVE', '5.7568550549278195', '7.6166879692304175', 40),
            (35, 'CONSTANT', 'DEACTIVE', '5.3338145352088935', '7.725975147009773', 40),
            (40, 'CONSTANT', 'DEACTIVE', '5.610144286301324', '7.744273527422188', 40),
            (45, 'CONSTANT', 'DEACTIVE', '5.595647472475857', '7.776198703646196', 40),
            (50, 'CONSTANT', 'DEACTIVE', '5.705850935605562', '7.874920670118165', 40),
            (55, 'ACCELERATE', 'DEACTIVE', '5.963933845811385', '7.896039085837933', 40),
            (60, 'CONSTANT', 'DEACTIVE', '5.251258761332192', '8.127531105215194', 40),
            (65, 'CONSTANT', 'ACTIVE', '6.477376936620799', '11.979033969202046', 40),
            (70, 'DECELERATE', 'ACTIVE', '0.8799236233881508', '10.293931060037542', 40),
            (75, 'DECELERATE', 'ACTIVE', '0.4257167875970119', '6.413795944050908', 40),
            (80, 'CONSTANT', 'ACTIVE', '0.2425811526836773', '5.675476087349574', 40),
            (85, 'DECELERATE', 'ACTIVE', '-0.05260859197266033', '3.899038546205176', 40),
            (90, 'DECELERATE', 'ACTIVE', '-0.1', '3.647891143497531', 40),
            (95, 'CONSTANT', 'ACTIVE', '-0.852448623638361', '3.837747726745005', 40),
            (100, 'CONSTANT', 'ACTIVE', '0.0', '4.107796932898755', 40),
            (105, 'CONSTANT', 'ACTIVE', '0.0', '3.946490609531721', 40),
            (110, 'CONSTANT', 'ACTIVE', '0.0', '3.9825367133161977', 40),
            (115, 'CONSTANT', 'ACTIVE', '0.010055064948787417', '3.9573612887197775', 40),
            (120, 'CONSTANT', 'ACTIVE', '-0.7367816285241267', '3.6783065774974517', 40),
            (125, 'CONSTANT', 'ACTIVE', '0.04817416442526857', '4.109150968241741', 40),
            (130, 'CONSTANT', 'ACTIVE', '0.0', '3.747016850186918', 40),
            (135, 'CONSTANT', 'ACTIVE', '0.0', '4.042012658767669', 40),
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
