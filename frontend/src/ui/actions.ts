/** Cancel, retry and delete a run, each after a confirmation (the runs list and the run page). */

import { api, type RunOut } from "../api/client.ts";
import { confirmDialog, toast } from "./dom.ts";

export type RunAction = "cancel" | "retry" | "delete";

const QUESTIONS: Record<RunAction, [string, string]> = {
  cancel: ["Cancel run #{id}? A running run stops at its worker's next report.", "Cancel run"],
  retry: ["Queue run #{id} again? It resumes from its last checkpoint.", "Retry run"],
  delete: ["Delete run #{id} with its metrics, trajectories and checkpoints? This cannot be undone.", "Delete run"],
};

/** Ask, then do it; true when it was done. */
export async function runAction(action: RunAction, run: Pick<RunOut, "id">): Promise<boolean> {
  const [question, label] = QUESTIONS[action];
  if (!(await confirmDialog(question.replace("{id}", String(run.id)), label, action !== "retry"))) return false;
  try {
    const path = { run_id: run.id };
    if (action === "cancel") await api.post("/api/runs/{run_id}/cancel", { path });
    else if (action === "retry") await api.post("/api/runs/{run_id}/retry", { path });
    else await api.delete("/api/runs/{run_id}", { path });
    toast(`Run #${run.id}: ${action === "cancel" ? "cancelled" : action === "retry" ? "queued again" : "deleted"}`);
    return true;
  } catch (error) {
    toast(`Run #${run.id}: ${action} failed — ${error instanceof Error ? error.message : String(error)}`, "error", 7000);
    return false;
  }
}
