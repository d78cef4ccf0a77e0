-- wrk script for web/tests/load.sh: POSTs score maps (varying the camera) or
-- rollouts, and counts the status codes of the answers.
local threads = {}

function setup(thread)
  table.insert(threads, thread)
end

function init(args)
  mode = args[1] or "heatmap"
  counts = {}
  n = 0
end

function request()
  n = n + 1
  local headers = { ["Content-Type"] = "application/json" }
  if mode == "rollout" then
    local body = string.format('{"level":"train","method":"sap","seed":%d,"max_steps":60}', n)
    return wrk.format("POST", "/api/rollouts", headers, body)
  end
  local body = string.format('{"level":"train","camera":%d}', (n * 37) % 3000)
  return wrk.format("POST", "/api/scores/heatmap", headers, body)
end

function response(status, headers, body)
  counts[status] = (counts[status] or 0) + 1
end

function done(summary, latency, requests)
  local total = {}
  for _, t in ipairs(threads) do
    for status, k in pairs(t:get("counts")) do
      total[status] = (total[status] or 0) + k
    end
  end
  for status, k in pairs(total) do
    io.write(string.format("status %d: %d\n", status, k))
  end
  io.write(string.format("latency p50 %.1f ms, p99 %.1f ms, max %.1f ms\n",
    latency:percentile(50) / 1000, latency:percentile(99) / 1000, latency.max / 1000))
end
