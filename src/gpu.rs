//! The one GPU context: picks and ranks adapters, honours environment overrides, negotiates
//! optional features within WebGPU's default limits, and reports what it chose. Several
//! detectors can share one context (`Arc<GpuContext>`).

use std::fmt;
use std::sync::{Arc, Mutex};

use crate::error::{Error, Result};

/// Environment variable selecting the backend: `vulkan`, `metal`, `dx12`, `gl` or `all`.
pub const ENV_BACKEND: &str = crate::env::BACKEND;
/// Environment variable selecting an adapter by a case-insensitive substring of its name.
pub const ENV_ADAPTER: &str = crate::env::ADAPTER;

const INSTALL_HINT: &str = "On Debian/Ubuntu without a GPU, install the software Vulkan driver: \
`sudo apt-get install -y mesa-vulkan-drivers` (lavapipe). Set GATED_SSD_BACKEND / \
GATED_SSD_ADAPTER to choose among several adapters.";

/// How to choose the adapter. `Default` reads the environment overrides.
#[derive(Debug, Clone)]
pub struct GpuOptions {
    /// Backends to consider (default: all, or `GATED_SSD_BACKEND`).
    pub backends: wgpu::Backends,
    /// Case-insensitive substring the adapter name must contain (default: `GATED_SSD_ADAPTER`).
    pub adapter_name: Option<String>,
    /// Request `shader-f16` when the adapter has it.
    pub want_f16: bool,
    /// Request subgroup operations when the adapter has them.
    pub want_subgroups: bool,
    /// Request timestamp queries when the adapter has them (GPU-side timing).
    pub want_timestamps: bool,
}

impl Default for GpuOptions {
    fn default() -> Self {
        GpuOptions {
            backends: wgpu::Backends::all(),
            adapter_name: None,
            want_f16: true,
            want_subgroups: true,
            want_timestamps: true,
        }
        .with_env()
    }
}

impl GpuOptions {
    /// The defaults with the environment applied, refusing a backend name it does not know
    /// (`Default` / [`GpuOptions::with_env`] ignore such a value).
    pub fn from_env() -> Result<Self> {
        if let (Some(b), _) = crate::env::gpu_vars() {
            if parse_backends(&b).is_none() {
                return Err(Error::InvalidOption {
                    option: ENV_BACKEND,
                    reason: format!("unknown backend {b:?}; use vulkan, metal, dx12, gl or all (comma-separated)"),
                });
            }
        }
        Ok(Self::default())
    }

    /// Apply `GATED_SSD_BACKEND` and `GATED_SSD_ADAPTER` (falling back to wgpu's own
    /// `WGPU_BACKEND` / `WGPU_ADAPTER_NAME`); an unknown backend name is ignored here.
    pub fn with_env(mut self) -> Self {
        let (backend, adapter) = crate::env::gpu_vars();
        if let Some(b) = backend {
            self.backends = parse_backends(&b).unwrap_or(self.backends);
        }
        if adapter.is_some() {
            self.adapter_name = adapter;
        }
        self
    }
}

fn parse_backends(s: &str) -> Option<wgpu::Backends> {
    let mut out = wgpu::Backends::empty();
    for part in s.split(',').map(|p| p.trim().to_ascii_lowercase()) {
        out |= match part.as_str() {
            "vulkan" | "vk" => wgpu::Backends::VULKAN,
            "metal" | "mtl" => wgpu::Backends::METAL,
            "dx12" | "d3d12" => wgpu::Backends::DX12,
            "gl" | "gles" | "opengl" => wgpu::Backends::GL,
            "all" | "" => wgpu::Backends::all(),
            _ => return None,
        };
    }
    Some(out)
}

/// What the context chose, for logs and benchmark reports.
#[derive(Debug, Clone)]
pub struct AdapterReport {
    pub name: String,
    pub backend: String,
    pub device_type: String,
    pub driver: String,
    pub f16: bool,
    pub subgroups: bool,
    pub timestamps: bool,
    /// Subgroup size range (min, max) the adapter reports.
    pub subgroup_sizes: (u32, u32),
    /// Other adapters that were found and not chosen, best first.
    pub others: Vec<String>,
}

impl fmt::Display for AdapterReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} ({}, {}", self.name, self.backend, self.device_type)?;
        if !self.driver.is_empty() {
            write!(f, ", {}", self.driver)?;
        }
        write!(
            f,
            "; f16 {}, subgroups {} (size {}..{}), timestamps {})",
            yes(self.f16),
            yes(self.subgroups),
            self.subgroup_sizes.0,
            self.subgroup_sizes.1,
            yes(self.timestamps)
        )
    }
}

fn yes(b: bool) -> &'static str {
    if b {
        "yes"
    } else {
        "no"
    }
}

/// Device, queue and what was negotiated. Shared between detectors through `Arc`.
pub struct GpuContext {
    pub(crate) device: wgpu::Device,
    pub(crate) queue: wgpu::Queue,
    report: AdapterReport,
    features: wgpu::Features,
    limits: wgpu::Limits,
    lost: Arc<Mutex<Option<String>>>,
    uncaptured: Arc<Mutex<Vec<String>>>,
    pub(crate) pipeline_cache: crate::pipeline_cache::PersistentCache,
    /// Error-scope verdicts of load-time work not yet awaited (browser only).
    verdicts: Verdicts,
    /// Unique in this process (see [`GpuContext::id`]).
    id: u64,
}

impl fmt::Debug for GpuContext {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("GpuContext").field("adapter", &self.report).finish()
    }
}

fn rank(info: &wgpu::AdapterInfo) -> (u8, u8) {
    let ty = match info.device_type {
        wgpu::DeviceType::DiscreteGpu => 4,
        wgpu::DeviceType::IntegratedGpu => 3,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Cpu => 1,
        wgpu::DeviceType::Other => 0,
    };
    let backend = match info.backend {
        wgpu::Backend::Vulkan | wgpu::Backend::Metal | wgpu::Backend::Dx12 => 2,
        wgpu::Backend::Gl => 1,
        _ => 0,
    };
    (ty, backend)
}

impl GpuContext {
    /// Pick the best adapter per `GpuOptions::default()` (environment overrides applied).
    /// The context the environment asks for (`GATED_SSD_BACKEND`, `GATED_SSD_ADAPTER`); an
    /// unknown backend name is an error rather than silently trying every backend.
    pub fn new() -> Result<Arc<Self>> {
        Self::with_options(&GpuOptions::from_env()?)
    }

    pub fn with_options(opts: &GpuOptions) -> Result<Arc<Self>> {
        pollster::block_on(Self::create(opts))
    }

    /// [`GpuContext::with_options`] without blocking (a browser page cannot block).
    pub async fn with_options_async(opts: &GpuOptions) -> Result<Arc<Self>> {
        Self::create(opts).await
    }

    async fn create(opts: &GpuOptions) -> Result<Arc<Self>> {
        let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
        desc.backends = opts.backends;
        let instance = wgpu::Instance::new(desc);
        let mut adapters: Vec<wgpu::Adapter> = instance
            .enumerate_adapters(opts.backends)
            .await
            .into_iter()
            .filter(|a| a.get_downlevel_capabilities().flags.contains(wgpu::DownlevelFlags::COMPUTE_SHADERS))
            .collect();
        if let Some(want) = &opts.adapter_name {
            let want = want.to_lowercase();
            adapters.retain(|a| a.get_info().name.to_lowercase().contains(&want));
        }
        adapters.sort_by_key(|a| std::cmp::Reverse(rank(&a.get_info())));
        let filter = match &opts.adapter_name {
            Some(n) => format!(" matching {n:?} on backends {:?}", opts.backends),
            None => format!(" on backends {:?}", opts.backends),
        };
        let mut last_err = None;
        let others: Vec<String> = adapters
            .iter()
            .map(|a| {
                let i = a.get_info();
                format!("{} ({:?})", i.name, i.backend)
            })
            .collect();
        for (i, adapter) in adapters.iter().enumerate() {
            match Self::open(adapter, opts, others[i + 1..].to_vec()).await {
                Ok(ctx) => return Ok(Arc::new(ctx)),
                Err(e) => last_err = Some(e),
            }
        }
        Err(last_err.unwrap_or(Error::NoAdapter { filter, hint: INSTALL_HINT }))
    }

    async fn open(adapter: &wgpu::Adapter, opts: &GpuOptions, others: Vec<String>) -> Result<Self> {
        let info = adapter.get_info();
        let have = adapter.features();
        let mut features = wgpu::Features::empty();
        let mut want = |flag: wgpu::Features, on: bool| {
            if on && have.contains(flag) {
                features |= flag;
            }
        };
        want(wgpu::Features::SHADER_F16, opts.want_f16);
        want(wgpu::Features::SUBGROUP, opts.want_subgroups);
        want(wgpu::Features::TIMESTAMP_QUERY, opts.want_timestamps);
        features |= crate::pipeline_cache::PersistentCache::feature(have);
        // WebGPU's default limits: what every conforming adapter offers, so a plan that fits
        // here fits everywhere (Jetson, desktop, lavapipe).
        let limits = wgpu::Limits::default();
        let adapter_limits = adapter.limits();
        if let Some(reason) = limits_shortfall(&limits, &adapter_limits) {
            return Err(Error::Unsupported(format!("{}: {reason}", info.name)));
        }
        let (device, queue) = adapter
            .request_device(&wgpu::DeviceDescriptor {
                label: Some("gated-ssd"),
                required_features: features,
                required_limits: limits.clone(),
                experimental_features: wgpu::ExperimentalFeatures::disabled(),
                memory_hints: wgpu::MemoryHints::Performance,
                trace: wgpu::Trace::Off,
            })
            .await
            .map_err(|e| Error::DeviceRequest { adapter: info.name.clone(), reason: e.to_string() })?;
        let lost = Arc::new(Mutex::new(None));
        let lost2 = lost.clone();
        device.set_device_lost_callback(move |reason, msg| {
            if let Ok(mut l) = lost2.lock() {
                *l = Some(format!("{reason:?}: {msg}"));
            }
        });
        // Without a handler wgpu panics on errors outside an error scope; keep them instead.
        let uncaptured = Arc::new(Mutex::new(Vec::new()));
        let unc2 = uncaptured.clone();
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            if let Ok(mut v) = unc2.lock() {
                v.push(e.to_string());
            }
        }));
        let report = AdapterReport {
            name: info.name.clone(),
            backend: format!("{:?}", info.backend),
            device_type: format!("{:?}", info.device_type),
            driver: [info.driver.as_str(), info.driver_info.as_str()]
                .iter()
                .filter(|s| !s.is_empty())
                .cloned()
                .collect::<Vec<_>>()
                .join(" "),
            // f16 storage also uses pack2x16float/unpack2x16float (the packed kernels),
            // which need this downlevel flag (every Vulkan, Metal and DX12 adapter has it).
            f16: features.contains(wgpu::Features::SHADER_F16)
                && adapter.get_downlevel_capabilities().flags.contains(wgpu::DownlevelFlags::SHADER_F16_IN_F32),
            subgroups: features.contains(wgpu::Features::SUBGROUP),
            timestamps: features.contains(wgpu::Features::TIMESTAMP_QUERY),
            subgroup_sizes: (info.subgroup_min_size, info.subgroup_max_size),
            others,
        };
        let pipeline_cache = crate::pipeline_cache::PersistentCache::open(&device, &info, features);
        let verdicts = Verdicts::default();
        static NEXT_ID: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
        let id = NEXT_ID.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        Ok(GpuContext { device, queue, report, features, limits, lost, uncaptured, pipeline_cache, verdicts, id })
    }

    /// What was chosen: adapter, backend, driver, optional features.
    pub fn report(&self) -> &AdapterReport {
        &self.report
    }

    /// A number no other context of this process has: what caches keyed by context use, since
    /// wgpu's device handles are only unique within their instance (each context has its own).
    pub fn id(&self) -> u64 {
        self.id
    }

    /// Features enabled on the device.
    pub fn features(&self) -> wgpu::Features {
        self.features
    }

    /// Limits requested from the device (WebGPU defaults).
    pub fn limits(&self) -> &wgpu::Limits {
        &self.limits
    }

    pub fn device(&self) -> &wgpu::Device {
        &self.device
    }

    pub fn queue(&self) -> &wgpu::Queue {
        &self.queue
    }

    /// Errors out if the device has been lost, or an uncaptured GPU error happened.
    pub fn check(&self, context: &str) -> Result<()> {
        if let Some(reason) = self.lost.lock().ok().and_then(|l| l.clone()) {
            return Err(Error::DeviceLost { reason });
        }
        if let Ok(mut v) = self.uncaptured.lock() {
            if let Some(first) = v.drain(..).next() {
                return Err(Error::Gpu { context: context.to_string(), message: first });
            }
        }
        Ok(())
    }

    /// Run `f` inside out-of-memory and validation error scopes and turn what they catch into
    /// typed errors (blocking wrapper of [`GpuContext::scoped_async`], for load-time work).
    #[cfg(not(target_arch = "wasm32"))]
    pub fn scoped<T>(&self, context: &str, f: impl FnOnce() -> T) -> Result<T> {
        pollster::block_on(self.scoped_async(context, f))
    }

    /// [`GpuContext::scoped`], awaiting the scopes' verdicts instead of blocking on them.
    pub async fn scoped_async<T>(&self, context: &str, f: impl FnOnce() -> T) -> Result<T> {
        self.check(context)?;
        let oom = self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let val = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let out = f();
        // Both scopes are popped before the first await: the scope stack is per thread, and
        // nothing else may push onto it in between.
        let (v, o) = (val.pop(), oom.pop());
        let (v, o) = (v.await, o.await);
        verdict(context, v, o)?;
        self.check(context)?;
        Ok(out)
    }

    /// [`GpuContext::scoped`] in a browser, where nothing may block: the scopes' verdicts are
    /// kept for [`GpuContext::load_verdict`] to await, which every load path in `web` does.
    #[cfg(target_arch = "wasm32")]
    pub fn scoped<T>(&self, context: &str, f: impl FnOnce() -> T) -> Result<T> {
        self.check(context)?;
        let oom = self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let val = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let out = f();
        let (v, o) = (val.pop(), oom.pop());
        self.verdicts.0.borrow_mut().push((context.to_string(), Box::pin(async move { (v.await, o.await) })));
        Ok(out)
    }

    /// Let `submission` finish so that the map callbacks waiting on it can fire. This is the
    /// one place where native and the browser differ: native wgpu runs callbacks only inside
    /// `poll`, so it waits here for that submission (not the whole queue); in the browser
    /// the event loop runs them and the caller's await yields to it.
    pub(crate) fn settle(&self, submission: &wgpu::SubmissionIndex, context: &str) -> Result<()> {
        #[cfg(not(target_arch = "wasm32"))]
        if let Err(e) =
            self.device.poll(wgpu::PollType::Wait { submission_index: Some(submission.clone()), timeout: None })
        {
            self.check(context)?;
            return Err(match e {
                // The submission never ran (a destroyed or lost device fails every submission
                // without a validation error), so nothing waiting on it will complete.
                // It is recorded as the loss, so that later work on this context fails early.
                wgpu::PollError::WrongSubmissionIndex(..) => {
                    let reason = format!("{context}: the submission failed ({e})");
                    if let Ok(mut l) = self.lost.lock() {
                        l.get_or_insert_with(|| reason.clone());
                    }
                    Error::DeviceLost { reason }
                }
                wgpu::PollError::Timeout => Error::Gpu { context: context.to_string(), message: e.to_string() },
            });
        }
        #[cfg(target_arch = "wasm32")]
        let _ = submission;
        self.check(context)
    }

    /// Block until the queue is idle (or the device is lost).
    pub fn wait(&self, context: &str) -> Result<()> {
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| Error::Gpu { context: context.to_string(), message: e.to_string() })?;
        self.check(context)
    }

    /// Simulate a lost device (tests of the recovery path).
    #[doc(hidden)]
    pub fn destroy_for_test(&self) {
        self.device.destroy();
    }
}

fn limits_shortfall(want: &wgpu::Limits, have: &wgpu::Limits) -> Option<String> {
    let checks: [(&str, u64, u64); 5] = [
        ("max_storage_buffer_binding_size", want.max_storage_buffer_binding_size, have.max_storage_buffer_binding_size),
        ("max_buffer_size", want.max_buffer_size, have.max_buffer_size),
        (
            "max_storage_buffers_per_shader_stage",
            want.max_storage_buffers_per_shader_stage as u64,
            have.max_storage_buffers_per_shader_stage as u64,
        ),
        (
            "max_compute_invocations_per_workgroup",
            want.max_compute_invocations_per_workgroup as u64,
            have.max_compute_invocations_per_workgroup as u64,
        ),
        (
            "max_compute_workgroup_storage_size",
            want.max_compute_workgroup_storage_size as u64,
            have.max_compute_workgroup_storage_size as u64,
        ),
    ];
    checks.iter().find(|(_, w, h)| h < w).map(|(n, w, h)| format!("{n} is {h}, gated-ssd needs {w}"))
}

/// A scope's verdict as a typed error: out of memory first, then validation.
fn verdict(context: &str, validation: Option<wgpu::Error>, oom: Option<wgpu::Error>) -> Result<()> {
    if oom.is_some() {
        return Err(Error::OutOfMemory { context: context.to_string() });
    }
    match validation {
        Some(e) => Err(Error::Gpu { context: context.to_string(), message: e.to_string() }),
        None => Ok(()),
    }
}

/// Error-scope verdicts still to be awaited. A browser page cannot block on them, so there
/// [`GpuContext::scoped`] leaves them here for [`GpuContext::load_verdict`]; natively
/// `scoped` waits for each, and this holds nothing.
#[derive(Default)]
struct Verdicts(#[cfg(target_arch = "wasm32")] std::cell::RefCell<Vec<(String, PendingVerdict)>>);

/// The validation and out-of-memory verdicts of one scope.
#[cfg(target_arch = "wasm32")]
type PendingVerdict = std::pin::Pin<Box<dyn std::future::Future<Output = (Option<wgpu::Error>, Option<wgpu::Error>)>>>;

impl Verdicts {
    /// Await every pending verdict; the first error among them.
    #[cfg(target_arch = "wasm32")]
    async fn first_error(&self) -> Result<()> {
        let pending = std::mem::take(&mut *self.0.borrow_mut());
        let mut first = Ok(());
        for (context, p) in pending {
            let (v, o) = p.await;
            first = first.and(verdict(&context, v, o));
        }
        first
    }

    #[cfg(not(target_arch = "wasm32"))]
    async fn first_error(&self) -> Result<()> {
        Ok(())
    }
}

impl GpuContext {
    /// Await the verdicts of the load-time GPU work since the last call (pipelines, plan
    /// buffers): in a browser they arrive later than the work (see [`Verdicts`]); natively
    /// `scoped` has already reported them. Then [`GpuContext::check`].
    pub async fn load_verdict(&self, context: &str) -> Result<()> {
        self.verdicts.first_error().await?;
        self.check(context)
    }
}
