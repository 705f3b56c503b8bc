// The fleet list: each edge's state at a glance, click one to watch it.
// Built with DOM nodes and textContent only: names and errors come from
// edges and are never parsed as HTML.

function element(tag, className, text) {
  const node = document.createElement(tag);
  if (className) node.className = className;
  if (text !== undefined) node.textContent = text;
  return node;
}

/**
 * Renders `edges` (EdgeViews) into `list`; `onSelect(id)` when a row is
 * clicked, `onRemove(id)` for its remove button.
 */
export function renderFleet(list, edges, selectedId, { onSelect, onRemove }) {
  list.replaceChildren(
    ...edges.map((edge) => {
      const row = element('li', `edge state-${edge.link}${edge.id === selectedId ? ' selected' : ''}`);
      row.dataset.edge = edge.id;
      row.tabIndex = 0;
      row.addEventListener('click', () => onSelect(edge.id));
      row.addEventListener('keydown', (event) => event.key === 'Enter' && onSelect(edge.id));

      const head = element('div', 'edge-head');
      head.append(
        element('span', 'dot'),
        element('span', 'edge-name', edge.name || edge.id),
        element('span', 'edge-link', linkText(edge)),
      );
      const remove = element('button', 'remove', '×');
      remove.title = `remove ${edge.name || edge.id} from the fleet`;
      remove.addEventListener('click', (event) => {
        event.stopPropagation();
        onRemove(edge.id);
      });
      head.append(remove);

      const figures = element('div', 'edge-stats');
      for (const [name, value] of [
        ['model', `v${edge.model_version ?? '?'}`],
        ['fps', (edge.fps ?? 0).toFixed(1)],
        ['rounds', edge.rounds ?? 0],
        ['clicks', edge.clicks ?? 0],
        ['drops', edge.drops ?? 0],
      ]) {
        const stat = element('span', `stat stat-${name}`);
        stat.append(element('b', '', String(value)), ` ${name}`);
        figures.append(stat);
      }
      row.append(head, figures, element('div', 'edge-url', edge.url));
      if (edge.error) row.append(element('div', 'edge-error', edge.error));
      return row;
    }),
  );
}

function linkText(edge) {
  if (edge.link === 'lost' && edge.retry_in_s != null) return `lost · retry in ${edge.retry_in_s.toFixed(1)} s`;
  return edge.link;
}

/** Fills the push target list with every edge but the selected one. */
export function renderPushTargets(select, edges, selectedId) {
  const keep = select.value;
  select.replaceChildren(
    ...edges
      .filter((edge) => edge.id !== selectedId)
      .map((edge) => {
        const option = element('option', '', `${edge.name || edge.id} (${edge.id})`);
        option.value = edge.id;
        return option;
      }),
  );
  if ([...select.options].some((o) => o.value === keep)) select.value = keep;
}
