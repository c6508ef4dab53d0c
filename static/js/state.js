// The panel's shared state and the constants several modules read.

export const pamlab = {
  token: sessionStorage.getItem("pamlab-token"),
  user: JSON.parse(sessionStorage.getItem("pamlab-user") || "null"),
  ws: null,
  sessionId: null, // from the WebSocket's hello: sent with a run, so the arm holds if this panel goes away
  connected: false,
  reconnects: 0,
  samplesSeen: 0,
  samplesDropped: 0, // samples skipped because the page was behind the arm (liveplots.js LATE_S)
  framesDropped: 0, // plot frames not drawn for the same reason
  refilled: 0, // samples refilled from the run's record after a reload
  controllers: {},
  presets: [],
  schedules: [], // the newest version of every stored gain schedule (GET /api/tuning/schedules)
  status: null,
  stateName: "UNKNOWN",
  stateInfo: null, // the last state change seen: {state, reason, actor, wall}
  afterReset: false, // reset out of a latched state: the next step is lowering the arm
  pending: {},
  invalid: new Set(),
  paused: false,
  run: null, // the run on the live plots: {id, startT, endT, phases, liftS}
  marks: [], // live event markers on the control clock: {t, kind, label}
  dt: 0.001,
  plots: {},
  runPlots: {},
};

export const WINDOW_S = 30;
export const PLOT_HEIGHT = 256; // canvas height with the x axis (about 87 px): leaves more than 160 px of data
export const TOP_AXIS_PX = 34;
export const LATCHED = ["HOLD", "ESTOP", "FAULT"];
export const MARKED_EVENTS = ["gain_change", "controller_switched", "payload_change", "estop"];

// which state each command is for: the button says why it is greyed out
export const STATES_FOR = {
  start: ["IDLE"], "run-stop": ["RUNNING", "LOWERING", "POSITIONING"], reset: LATCHED, lower: ["IDLE", "HOLD", "RUNNING"],
  move: ["IDLE"],
};
export const START_BAND_DEG = 3; // a run starts only with the arm this close to its trajectory's start (the loop's band)
export const PAYLOAD_WARN_KG = 2; // the rig's payload and the typed one differ by more than this: say so
