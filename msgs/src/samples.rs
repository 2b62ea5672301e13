//! One sample of every routable message, with every sequence non-empty and awkward values
//! (negative, fractional, non-ASCII), so layout and cross-encoder tests see every field.

use crate::*;

pub fn all() -> Vec<Message> {
    let stamp = Time { sec: 12, nanosec: 345_678_901 };
    let header = Header { stamp, frame_id: "qube".into() };
    vec![
        QubeState {
            stamp,
            episode_id: 7,
            step: 2499,
            alpha: -0.0030679615757712823,
            beta: 0.25,
            voltage: -9.75,
            status: QubeState::STATUS_FAILED,
        }
        .into(),
        QubeCommand { stamp, episode_id: 7, step: 2498, voltage: 3.125 }.into(),
        EpisodeRequest {
            episode_id: 70,
            candidate_id: 3,
            gains: [0.35, -12.5, 1.25, -0.875],
            kappa: 0.42,
            delay_steps: 12,
            duration: 5.0,
            failure_angle: 0.3490658503988659,
            seed: 0xDEAD_BEEF_0123_4567,
            scenario: "mass_10g_long".into(),
            initial_state: [0.01, -0.02, 0.05, -0.08],
        }
        .into(),
        EpisodeResult {
            episode_id: 70,
            candidate_id: 3,
            mean_reward: -17.5,
            steps: 1234,
            stable: false,
            failed: true,
            fail_time: 2.468,
            fault: false,
            realised_delay: 1.5e-4,
            jitter: 2.5e-6,
        }
        .into(),
        Candidate { candidate_id: 3, gains: [0.35, -12.5, 1.25, -0.875], method: "mobo-gm".into() }.into(),
        Evaluation {
            candidate_id: 3,
            gains: [0.35, -12.5, 1.25, -0.875],
            performance_raw: -15.0,
            performance: 0.625,
            robustness_raw: 0.31,
            robustness: 0.69,
            robustness_kind: "gain+delay".into(),
            episodes: 45,
            stable_nominal: true,
            outlier: false,
            margins_raw: vec![0.31, 0.024],
            margins: vec![0.69, 0.2],
            episode_time: 182.25,
            reset_time: 96.5,
            rig: "/rig2/evaluator".into(),
        }
        .into(),
        ParetoFront {
            iteration: 2,
            hypervolume: 0.4,
            objective_names: vec!["performance".into(), "gain_margin".into()],
            points: vec![
                ParetoPoint { candidate_id: 1, gains: [1.0, 2.0, 3.0, 4.0], objectives: vec![0.5, 0.25], on_front: true, outlier: false },
                ParetoPoint {
                    candidate_id: 2,
                    gains: [-1.0, -2.0, -3.0, -4.0],
                    objectives: vec![0.125, 0.75],
                    on_front: false,
                    outlier: true,
                },
            ],
            elbow_candidate_id: 1,
        }
        .into(),
        Clock { clock: stamp }.into(),
        JointState {
            header: header.clone(),
            name: vec!["arm".into(), "pendulum".into()],
            position: vec![0.1, -0.2],
            velocity: vec![1.5, -2.5],
            effort: vec![0.75],
        }
        .into(),
        DiagnosticArray {
            header: header.clone(),
            status: vec![DiagnosticStatus {
                level: DiagnosticStatus::WARN,
                name: "plant: loop timing".into(),
                message: "jitter p99 42 µs".into(),
                hardware_id: "qube_servo2_usb:0".into(),
                values: vec![KeyValue { key: "p99_us".into(), value: "42".into() }],
            }],
        }
        .into(),
        StringMsg { data: "<robot name=\"qube\">µ</robot>".into() }.into(),
        Log {
            stamp,
            level: Log::WARN,
            name: "plant".into(),
            msg: "a loop message waited too long: délivré".into(),
            file: "nodes/dds/src/executor.rs".into(),
            function: "furuta_dds::executor".into(),
            line: 712,
        }
        .into(),
        TFMessage {
            transforms: vec![
                TransformStamped {
                    header: Header { stamp, frame_id: "base_link".into() },
                    child_frame_id: "arm_link".into(),
                    transform: Transform {
                        translation: Vector3 { x: 0.0, y: 0.0, z: 0.149 },
                        rotation: Quaternion { x: 0.0, y: 0.0, z: -0.25, w: 0.9682458365518543 },
                    },
                },
                TransformStamped {
                    header,
                    child_frame_id: "pendulum_link".into(),
                    transform: Transform {
                        translation: Vector3 { x: 0.085, y: -0.5, z: 1.5 },
                        rotation: Quaternion { x: 0.5, y: -0.5, z: 0.5, w: -0.5 },
                    },
                },
            ],
        }
        .into(),
    ]
}
