/** Light and dark themes: "auto" follows the system; the choice is kept in localStorage. */

export type ThemeChoice = "auto" | "light" | "dark";
const KEY = "swarmdeck.theme";
const media = window.matchMedia("(prefers-color-scheme: dark)");

export function themeChoice(): ThemeChoice {
  try {
    const saved = localStorage.getItem(KEY);
    if (saved === "light" || saved === "dark") return saved;
  } catch {
    // no storage
  }
  return "auto";
}

export function applyTheme(choice: ThemeChoice = themeChoice()): "light" | "dark" {
  const effective = choice === "auto" ? (media.matches ? "dark" : "light") : choice;
  document.documentElement.dataset.theme = effective;
  document.documentElement.style.colorScheme = effective;
  window.dispatchEvent(new Event("swarmdeck:theme"));
  return effective;
}

export function setTheme(choice: ThemeChoice): "light" | "dark" {
  try {
    if (choice === "auto") localStorage.removeItem(KEY);
    else localStorage.setItem(KEY, choice);
  } catch {
    // no storage
  }
  return applyTheme(choice);
}

media.addEventListener("change", () => {
  if (themeChoice() === "auto") applyTheme("auto");
});
