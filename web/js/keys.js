// The keyboard: one table that both binds the keys and fills the help overlay.

/** The bindings: which keys, what they do (the `action` names main.js gives). */
export const KEYS = [
  { keys: ['s'], action: 'stop', label: 'stop tracking' },
  { keys: ['p'], action: 'pause', label: 'pause / resume training' },
  { keys: ['u', 'Ctrl-Z'], action: 'undo', label: 'undo the last click' },
  { keys: ['r'], action: 'reset', label: 'reset the model (asks first)' },
  { keys: ['?'], action: 'help', label: 'this help' },
  { keys: ['Esc'], action: 'closeHelp', label: 'close this help' },
];

/** What the mouse does on the video (listed in the help overlay too). */
export const GESTURES = [
  ['click', 'the target is here: train on it and track it'],
  ['right-click, Shift-click', 'this detection is wrong (negative click)'],
];

function actionOf(event) {
  if ((event.ctrlKey || event.metaKey) && event.key.toLowerCase() === 'z') return 'undo';
  if (event.ctrlKey || event.metaKey || event.altKey) return null;
  if (event.key === 'Escape') return 'closeHelp';
  return KEYS.find((k) => k.keys.includes(event.key))?.action ?? null;
}

/** Calls `actions[name]()` for each bound key pressed outside a form field. */
export function bindKeys(actions) {
  document.addEventListener('keydown', (event) => {
    if (event.target.closest?.('input, select, textarea')) return;
    const action = actionOf(event);
    if (!action || !actions[action]) return;
    event.preventDefault();
    actions[action]();
  });
}

/** The help overlay's content. */
export function renderHelp(container) {
  const table = document.createElement('table');
  const row = (keys, label) => {
    const tr = table.insertRow();
    const cell = tr.insertCell();
    for (const key of keys) {
      const kbd = document.createElement('kbd');
      kbd.textContent = key;
      cell.append(kbd, ' ');
    }
    tr.insertCell().textContent = label;
  };
  for (const [gesture, label] of GESTURES) row([gesture], label);
  for (const k of KEYS) row(k.keys, k.label);
  container.append(table);
}
