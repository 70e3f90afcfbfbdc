// Chart.js, registered once with only what the dashboard's line charts use, in the dark theme.
import {
  Chart,
  type ChartDataset,
  Legend,
  LinearScale,
  LineController,
  LineElement,
  PointElement,
  Tooltip,
} from "chart.js";

Chart.register(LineController, LineElement, PointElement, LinearScale, Legend, Tooltip);
Chart.defaults.color = "#c8c8c8";
Chart.defaults.borderColor = "#363a42";
Chart.defaults.font.size = 11;

export const PALETTE = ["#4ea1ff", "#ffb347", "#7bd88f", "#ff7b72", "#c792ea", "#f7e463", "#5fd7d7", "#aaaaaa"];

export type LineSet = ChartDataset<"line", { x: number; y: number }[]>;

export function colour(i: number): string {
  return PALETTE[i % PALETTE.length];
}

/** A line chart of (x, y) series, or null where the canvas cannot draw (tests, old browsers). */
export function lineChart(
  canvas: HTMLCanvasElement,
  datasets: LineSet[],
  opts: { xTitle: string; yTitle?: string; y1Title?: string },
): Chart<"line", { x: number; y: number }[]> | null {
  if (!canvas.getContext("2d")) return null;
  const scales: Record<string, object> = {
    x: { type: "linear", title: { display: true, text: opts.xTitle }, ticks: { precision: 0 } },
    y: { type: "linear", title: { display: !!opts.yTitle, text: opts.yTitle ?? "" } },
  };
  if (opts.y1Title) {
    scales.y1 = { type: "linear", position: "right", grid: { drawOnChartArea: false }, title: { display: true, text: opts.y1Title } };
  }
  return new Chart<"line", { x: number; y: number }[]>(canvas, {
    type: "line",
    data: { datasets },
    options: {
      animation: false,
      maintainAspectRatio: false,
      parsing: false,
      normalized: true,
      interaction: { mode: "nearest", intersect: false },
      elements: { point: { radius: 2 }, line: { borderWidth: 1.5 } },
      plugins: { legend: { position: "bottom", labels: { boxWidth: 12 } } },
      scales,
    },
  });
}
