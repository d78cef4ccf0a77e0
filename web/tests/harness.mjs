// What the page's check scripts share: headless Chromium as CI has it, and
// checks that all run (one failing does not hide the others) and end the
// script non-zero naming each one that failed.
import { chromium } from 'playwright-core';

export const launch = () => chromium.launch({
  executablePath: process.env.CHROMIUM || '/usr/bin/chromium',
  args: ['--headless', '--no-sandbox', '--disable-gpu', '--disable-background-networking',
    '--disable-component-update', '--disable-sync'],
});

const failed = [];

export const check = (ok, what) => {
  if (ok) console.log(`ok: ${what}`);
  else { console.log(`FAILED: ${what}`); failed.push(what); }
};

// A check whose waiting timed out is a failure, not a crash of the script.
export const attempt = async (what, body) => {
  try { await body(); } catch (e) { check(false, `${what} (${String(e.message).split('\n')[0]})`); }
};

export const finish = () => {
  if (!failed.length) return;
  console.error(`${failed.length} failed:\n- ${failed.join('\n- ')}`);
  process.exit(1);
};
